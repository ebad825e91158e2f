"""What model is being served."""

from __future__ import annotations

from fastapi import APIRouter

from service.api.deps import StateDep, ValueModelDep
from service.api.schemas import ModelInfo
from service.errors import error_responses

router = APIRouter(tags=["model"])


@router.get("/v1/model", response_model=ModelInfo, responses=error_responses(503))
async def model_info(model: ValueModelDep, state: StateDep) -> ModelInfo:
    m = model.metadata
    calibration = state.stop_distances
    selection = model.selection  # None where the runtime was named
    return ModelInfo(
        classes=list(m.classes),
        actions=list(m.actions),
        input_size=list(m.input_size),
        architecture=m.architecture,
        checkpoint=model.checkpoint,
        trained=m.trained,
        runtime=model.runtime.name,
        runtime_selection=None if selection is None else selection.to_dict(),
        metadata=m.to_dict(),
        stop_distances={k: dict(v) for k, v in calibration.table.items()},
        stop_distances_source=calibration.source,
    )
