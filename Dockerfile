FROM python:3.11-slim

# torch from its CPU wheels: the default index's torch is a several-GB CUDA build. Point TORCH_INDEX_URL elsewhere
# (a mirror, or https://download.pytorch.org/whl/cu124 for a GPU build) with --build-arg.
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu

WORKDIR /app
COPY pyproject.toml README.md LICENSE ./
COPY sim sim
COPY models models
COPY service service
COPY clients clients
COPY worlds worlds
COPY bundles bundles
# torch first, from the CPU index (the version pinned in pyproject.toml), then the project from PyPI
RUN pip install --no-cache-dir --index-url "$TORCH_INDEX_URL" \
        "$(python -c "import tomllib; print(next(d for d in tomllib.load(open('pyproject.toml', 'rb'))['project']['optional-dependencies']['train'] if d.startswith('torch')))")" \
    && pip install --no-cache-dir '.[service]'

# A user without rights on the installed code. What it writes goes to two volumes: the store (/data) and the
# caches (/cache: compiled numba kernels and built terrains, rebuilt in seconds to minutes when empty).
RUN useradd --create-home --uid 10001 planner && mkdir -p /data /cache && chown planner:planner /data /cache
ENV DRP_WORLDS_DIR=/app/worlds DRP_BUNDLES_DIR=/app/bundles DRP_DATA_DIR=/data DRP_CACHE_DIR=/cache \
    NUMBA_CACHE_DIR=/cache/numba DRP_HOST=0.0.0.0 DRP_PORT=8000
VOLUME ["/data", "/cache"]
USER planner
EXPOSE 8000
# start-period: the first start compiles the kernels and loads the models (a minute or two on 2 cores) before
# /readyz can answer; failures in that window do not count.
HEALTHCHECK --interval=10s --timeout=5s --start-period=180s --retries=3 \
    CMD ["python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=4)"]
CMD ["python", "-m", "service"]
