# The service, and the benchmark as a one-shot client of it:
#   docker compose up -d api
#   docker compose run --rm bench
# Replicas on a shared PostgreSQL behind HAProxy (port 8080), the layout deploy/local.py runs without Docker:
#   docker compose --profile replicas up -d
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
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: planner
      POSTGRES_PASSWORD: ${DRP_POSTGRES_PASSWORD:-planner}
      POSTGRES_DB: planner
    volumes:
      - planner-postgres:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "planner", "-d", "planner"]
      interval: 5s
      timeout: 5s
      retries: 10
    profiles: ["replicas"]
  api-1: &replica
    image: diffusion-rl-planner:latest
    environment:
      - DRP_API_KEY
      - DRP_STORE_URL=postgresql://planner:${DRP_POSTGRES_PASSWORD:-planner}@postgres:5432/planner
      # behind the proxy: the client is the address it forwards, and the proxy caps connections per client
      - DRP_TRUST_FORWARDED_FOR=true
      - DRP_MAX_CONNECTIONS_PER_CLIENT=0
    volumes:
      - planner-cache:/cache
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz', timeout=4)"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 180s
    profiles: ["replicas"]
  api-2: *replica
  proxy:
    image: haproxy:2.8
    volumes:
      - ./deploy/haproxy.cfg:/usr/local/etc/haproxy/haproxy.cfg:ro
      - ./deploy/errors:/usr/local/etc/haproxy/errors:ro
    ports:
      - "127.0.0.1:8080:8080"
    depends_on:
      api-1:
        condition: service_healthy
      api-2:
        condition: service_healthy
    profiles: ["replicas"]
volumes:
  planner-data:
  planner-cache:
  planner-postgres:
