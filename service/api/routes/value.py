"""POST /v1/value: score images with the learned value function.

``POST /value`` is the same operation under the unversioned path the service was first
specified with; ``/v1/...`` is the versioned form every other route has.
"""

from __future__ import annotations

import asyncio

from fastapi import APIRouter, Request

from client.wire import decode_images
from service.api.deps import SettingsDep, ValueModelDep
from service.api.schemas import ValueRequest, ValueResponse
from service.api.waiting import request_deadline, while_wanted
from service.errors import RouteError, error_responses

router = APIRouter(tags=["value"])


@router.post(
    "/value",
    response_model=ValueResponse,
    responses=error_responses(413, 422, 503),
    summary="Value (unversioned path)",
    description="The same operation as POST /v1/value, under the unversioned path.",
    operation_id="value_unversioned",
)
@router.post("/v1/value", response_model=ValueResponse, responses=error_responses(413, 422, 503))
async def value(
    body: ValueRequest, model: ValueModelDep, settings: SettingsDep, request: Request
) -> ValueResponse:
    """One row of per-class values (max over actions) per image, in request order.

    503 OVERLOADED (with Retry-After) when the model's queue is full; an X-Request-Timeout
    deadline that passes is 503 DEADLINE_EXCEEDED, and a client that leaves has its work dropped.
    """
    if len(body.images) > settings.max_images:
        raise RouteError(
            422,
            "TOO_MANY_IMAGES",
            f"{len(body.images)} images exceed the limit of {settings.max_images} per request",
            {"count": len(body.images), "max_images": settings.max_images},
        )
    deadline = request_deadline(request)
    # Before paying for the decoding.
    admission = model.batcher.admit(len(body.images), deadline and deadline.at)
    images = await asyncio.to_thread(
        decode_images,
        body.images,
        max_side=settings.max_image_side,
        max_pixels=settings.max_request_pixels,
    )
    work = model.predict(images, deadline and deadline.at, admission)
    q = await while_wanted(request, work, deadline)  # (N, C, A)
    return ValueResponse(
        classes=list(model.metadata.classes),
        values=q.max(axis=2).tolist(),
        q_values=q.tolist(),
    )
