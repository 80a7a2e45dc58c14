FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md ./
COPY sim sim
COPY models models
COPY service service
COPY clients clients
# torch is pinned in pyproject.toml (2.13.0); the shipped checkpoints are in models/checkpoints.
RUN pip install --no-cache-dir .
EXPOSE 8000
CMD ["python", "-m", "service", "--host", "0.0.0.0", "--port", "8000"]
