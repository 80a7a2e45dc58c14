FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY sim sim
COPY models models
COPY service service
COPY clients clients
COPY worlds worlds
COPY bundles bundles
# the world files and the fitted bundles are data beside the packages, found through these in an installed copy
ENV DRP_WORLDS_DIR=/app/worlds DRP_BUNDLES_DIR=/app/bundles
# torch is pinned in pyproject.toml (2.13.0); the shipped checkpoints are in models/checkpoints.
RUN pip install --no-cache-dir .
EXPOSE 8000
CMD ["python", "-m", "service", "--host", "0.0.0.0", "--port", "8000"]
