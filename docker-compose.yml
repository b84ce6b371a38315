# sensorimotor in containers: a Zenoh router, one container per service, everything wired
# through the router (services join it in client mode). The gateway binds all interfaces
# inside its container, so it needs an API token:
#
#   SENSORIMOTOR_API_TOKEN=$(openssl rand -hex 16) docker compose up --build
#   curl -s http://127.0.0.1:8000/v1/models/puma-ik/complete \
#        -H "Authorization: Bearer $SENSORIMOTOR_API_TOKEN" -H 'content-type: application/json' \
#        -d '{"given": {"x": 0.6579, "y": -0.0197, "z": -0.0314}}'
#
# A service added to sensorimotor_services.registry.SERVICES gets a container here too
# (tests/services/test_docker_compose.py checks that every one has).

x-sensorimotor: &sensorimotor
  build: .
  image: sensorimotor:latest
  restart: unless-stopped
  environment:
    SENSORIMOTOR_NAMESPACE: sensorimotor

services:
  router:
    <<: *sensorimotor
    command: ["sensorimotor", "serve", "router", "--listen", "tcp/0.0.0.0:7447"]
    ports:
      - "127.0.0.1:7447:7447"
    healthcheck:  # the slim image has no curl: Python checks that the router listens
      test: ["CMD", "python", "-c",
             "import socket; socket.create_connection(('127.0.0.1', 7447), timeout=2).close()"]
      interval: 5s
      timeout: 3s
      retries: 5

  psom:
    <<: *sensorimotor
    command: ["sensorimotor", "serve", "psom", "--connect", "tcp/router:7447", "--mode", "client",
              "--models-dir", "/data/models"]
    volumes:
      - models:/data/models
    depends_on:
      router:
        condition: service_healthy

  gateway:
    <<: *sensorimotor
    command: ["sensorimotor", "serve", "gateway", "--connect", "tcp/router:7447",
              "--mode", "client", "--host", "0.0.0.0", "--port", "8000"]
    environment:
      SENSORIMOTOR_NAMESPACE: sensorimotor
      SENSORIMOTOR_API_TOKEN: ${SENSORIMOTOR_API_TOKEN:?set SENSORIMOTOR_API_TOKEN to a secret of 16+ characters}
    ports:
      - "127.0.0.1:8000:8000"
    healthcheck:  # /healthz: 200 once the gateway and the PSOM server are alive, else 503
      test: ["CMD", "python", "-c",
             "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2)"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 30s
    depends_on:
      router:
        condition: service_healthy
      psom:
        condition: service_started

  arm-sim:
    <<: *sensorimotor
    command: ["sensorimotor", "serve", "arm-sim", "--connect", "tcp/router:7447", "--mode",
              "client"]
    depends_on:
      router:
        condition: service_healthy

  vision:
    <<: *sensorimotor
    command: ["sensorimotor", "serve", "vision", "--connect", "tcp/router:7447", "--mode",
              "client"]
    environment:
      SENSORIMOTOR_NAMESPACE: sensorimotor
      SENSORIMOTOR_CACHE_DIR: /data/cache  # the trained classifier, kept across restarts
    volumes:
      - cache:/data/cache
    depends_on:
      router:
        condition: service_healthy

  attention:
    <<: *sensorimotor
    command: ["sensorimotor", "serve", "attention", "--connect", "tcp/router:7447", "--mode",
              "client"]
    environment:
      SENSORIMOTOR_NAMESPACE: sensorimotor
      SENSORIMOTOR_CACHE_DIR: /data/cache  # the trained zoom cascade
    volumes:
      - cache:/data/cache
    depends_on:
      router:
        condition: service_healthy
      psom:
        condition: service_started

  # Only with `docker compose --profile record up`: everything into an MCAP file, a new one
  # (named by its start time) at every start, so a restart never overwrites a recording.
  recorder:
    <<: *sensorimotor
    profiles: ["record"]
    command: ["sensorimotor", "serve", "recorder", "/data/recordings/sensorimotor-{time}.mcap",
              "--connect", "tcp/router:7447", "--mode", "client"]
    volumes:
      - recordings:/data/recordings
    depends_on:
      router:
        condition: service_healthy

volumes:
  models:
  recordings:
  cache:
