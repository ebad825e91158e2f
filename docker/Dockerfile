# syntax=docker/dockerfile:1
# The VLV navigation server on CPU: a builder stage makes a virtual environment with a CPU-only
# torch and the project (extra redis) installed non-editable, so the shipped default model
# (package data: service/model/default/vlv-qnet.pt) is inside it; the runtime stage is a
# slim image with that environment, a non-root user and a HEALTHCHECK on /healthz.
#
#   docker build -f docker/Dockerfile -t vlv-nav .        # from the repository root
#   docker run --rm -p 127.0.0.1:8000:8000 vlv-nav         # this machine only (docker/README.md)
#
# Both stages must use the same base image: the venv's python is a link to the base's.
ARG PYTHON_IMAGE=python:3.11-slim

# ---- builder ------------------------------------------------------------------------------------
FROM ${PYTHON_IMAGE} AS builder

ENV PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PYTHONDONTWRITEBYTECODE=1

# A compiler, in case a dependency (scikit-fmm) has no wheel for this platform; builder only.
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*

RUN python -m venv /opt/venv
ENV PATH=/opt/venv/bin:$PATH

# torch first, from PyTorch's CPU index: a plain `pip install torch` pulls a multi-GB CUDA build.
# Its own layer, so editing the code does not download it again.
ARG TORCH_VERSION=2.13.0
RUN pip install --upgrade pip \
    && pip install "torch==${TORCH_VERSION}" --index-url https://download.pytorch.org/whl/cpu

WORKDIR /src
# pyproject names README.md as the readme, so the build needs it.
COPY pyproject.toml README.md ./
COPY service ./service
COPY client ./client
COPY sim_runner ./sim_runner
# Non-editable: the packages and their package data are copied into the venv.
RUN pip install ".[redis]"

# Fail the build, not the first request: CPU-only torch, the default model in the venv
# (run from / so that /src/service cannot stand in for the installed package).
RUN cd / && python -c "\
import torch; from service.model import DEFAULT_CHECKPOINT as p; \
assert torch.version.cuda is None, torch.version.cuda; \
assert '/opt/venv/' in str(p) and p.is_file() and p.stat().st_size > 1_000_000, p; \
print('torch', torch.__version__, '- default model', p, p.stat().st_size, 'bytes')"

# ---- runtime ------------------------------------------------------------------------------------
FROM ${PYTHON_IMAGE} AS runtime

ARG APP_UID=10001
RUN groupadd --system --gid "${APP_UID}" vlv \
    && useradd --system --uid "${APP_UID}" --gid vlv --home-dir /home/vlv --create-home \
        --shell /usr/sbin/nologin vlv

# The venv holds the application (service, client, sim_runner) and the default model.
COPY --from=builder /opt/venv /opt/venv

ENV PATH=/opt/venv/bin:$PATH \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    HOME=/home/vlv \
    VLV_HOST=0.0.0.0 \
    VLV_PORT=8000

WORKDIR /home/vlv
USER vlv:vlv

# As the user that serves: every compiled dependency loads and the model file is readable.
RUN python -c "\
import cv2, onnxruntime, redis, skfmm, torch; import service.app; \
from service.model import DEFAULT_CHECKPOINT as p; open(p, 'rb').read(16); print('ok', p)"

EXPOSE 8000

# No curl in slim images: python asks /healthz on the port the server listens on.
HEALTHCHECK --interval=30s --timeout=5s --start-period=90s --retries=3 \
    CMD ["python", "-c", "import os, sys, urllib.request; url = 'http://127.0.0.1:%s/healthz' % os.environ.get('VLV_PORT', '8000'); sys.exit(0 if urllib.request.urlopen(url, timeout=4).status == 200 else 1)"]

CMD ["python", "-m", "service"]
