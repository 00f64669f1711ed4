# The planning service, a runner of the service tests against it, and SUMO driving it.
#   docker compose -f docker/compose.yaml up -d hopeplan          # the service alone
#   make docker-test                                              # the tests against it
#   docker compose -f docker/compose.yaml run --rm sumo           # SUMO drives it over Zenoh
# BASE_IMAGE: the base of every image (default the public python:3.11-slim; see
# docker/offline-base.sh for machines without that registry).
x-build: &build
  context: ..
  dockerfile: docker/Dockerfile
  args:
    BASE_IMAGE: ${BASE_IMAGE:-python:3.11-slim}

services:
  hopeplan:
    image: hopeplan:latest
    build:
      <<: *build
      target: runtime
    environment:
      HOPEPLAN_DEADLINE_MS: "200"
    ports:  # docker/test.sh sets these to any free port
      - "${HOPEPLAN_HOST_HTTP:-127.0.0.1:8000}:8000"
      - "${HOPEPLAN_HOST_ZENOH:-127.0.0.1:7447}:7447"
    stop_signal: SIGTERM
    stop_grace_period: 10s

  # The service tests, pointed at the container above (tests that need a service process of
  # their own start it in this container). Their plans are lock-step: none depends on load.
  # One test process: on the host each test process has a service of its own, here they would
  # share one, and a test that counts the service's plans would count another's too.
  tests:
    image: hopeplan-tests:latest
    build:
      <<: *build
      target: test
    profiles: ["test"]
    depends_on:
      hopeplan:
        condition: service_healthy
    environment:
      HOPEPLAN_URL: http://hopeplan:8000
      HOPEPLAN_ZENOH: tcp/hopeplan:7447
    command: ["python", "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/service"]

  # The shipped SUMO scenario (crest) driving the service above over Zenoh, lock-step.
  sumo:
    image: hopeplan-sumo:latest
    build:
      <<: *build
      target: sumo
    profiles: ["sumo"]
    depends_on:
      hopeplan:
        condition: service_healthy
    command: ["hopeplan", "sumo", "crest", "--transport", "zenoh",
              "--zenoh-connect", "tcp/hopeplan:7447", "--out", "/tmp/sumo-crest.json"]
