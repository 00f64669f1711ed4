# The planning service, and a runner of the service tests against it.
#   docker compose -f docker/compose.yaml up --build --exit-code-from tests
services:
  hopeplan:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: runtime
    environment:
      HOPEPLAN_DEADLINE_MS: "200"
    ports:
      - "127.0.0.1:8000:8000"
      - "127.0.0.1:7447:7447"
    stop_signal: SIGTERM
    stop_grace_period: 10s

  tests:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      target: test
    depends_on:
      hopeplan:
        condition: service_healthy
    environment:
      HOPEPLAN_URL: http://hopeplan:8000
      HOPEPLAN_ZENOH: tcp/hopeplan:7447
    command: ["python", "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/service"]
