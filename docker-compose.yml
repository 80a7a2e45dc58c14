# The service, and the benchmark as a one-shot client of it:
#   docker compose up -d api
#   docker compose run --rm bench
# torch comes from its CPU wheels; another index: TORCH_INDEX_URL=... docker compose build
services:
  api:
    build:
      context: .
      args:
        TORCH_INDEX_URL: ${TORCH_INDEX_URL:-https://download.pytorch.org/whl/cpu}
    image: diffusion-rl-planner:latest
    environment:
      # passed only when set on the host: an empty DRP_API_KEY makes the service refuse to start
      - DRP_API_KEY
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - planner-data:/data
      - planner-cache:/cache
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=4)"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 180s
  bench:
    image: diffusion-rl-planner:latest
    depends_on:
      api:
        condition: service_healthy
    environment:
      - DRP_API_KEY
      - DRP_CACHE_DIR=/cache
    command: ["python", "-m", "sim.bench", "--server", "http://api:8000", "--methods",
              "diffusion_rl,diffusion_rl_map", "--episodes", "100", "--out", "/out"]
    volumes:
      - planner-cache:/cache
      - ./out/bench-served:/out
    profiles: ["bench"]
volumes:
  planner-data:
  planner-cache:
