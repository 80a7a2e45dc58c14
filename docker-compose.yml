# The service, and the benchmark as a one-shot client of it:
#   docker compose up -d api
#   docker compose run --rm bench
services:
  api:
    build: .
    image: diffusion-rl-planner:latest
    command: ["python", "-m", "service", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      - DRP_DATA_DIR=/data
      # passed only when set on the host: an empty DRP_API_KEY makes the service refuse to start
      - DRP_API_KEY
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - planner-data:/data
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
      interval: 10s
      timeout: 5s
      retries: 12
  bench:
    image: diffusion-rl-planner:latest
    depends_on:
      api:
        condition: service_healthy
    environment:
      - DRP_API_KEY
    command: ["python", "-m", "sim.bench", "--server", "http://api:8000", "--methods",
              "diffusion_rl,diffusion_rl_map", "--episodes", "100", "--out", "/out"]
    volumes:
      - ./out/bench-served:/out
    profiles: ["bench"]
volumes:
  planner-data:
