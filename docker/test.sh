#!/usr/bin/env bash
# `make docker-test`: the service tests against the service's container, for real.
#
# Builds the runtime and test images (on BASE_IMAGE; unset: the public python:3.11-slim if it
# can be pulled, else the Debian-built base of docker/offline-base.sh), starts the service
# with docker/compose.yaml, runs the compose test runner against it, then checks what only
# the host can: the service runs as a non-root user, and SIGTERM stops it cleanly (exit 0)
# within its 10 s grace period. Everything is torn down at the end; the exit code is the
# runner's (or 1 for a failed check).
set -euo pipefail
cd "$(dirname "$0")/.."

project="hopeplan-test-$$"
say() { echo "docker-test: $*"; }

docker info > /dev/null 2>&1 || { say "no Docker engine answers (docker info)" >&2; exit 2; }

# BuildKit skips the stages a target does not need (the legacy builder builds every stage
# before it, the sumo stage too): use it where the client has it, through buildx, or built in
# (clients before 23).
client_major=$(docker version --format '{{.Client.Version}}' 2>/dev/null | cut -d. -f1)
if docker buildx version > /dev/null 2>&1 || [ "${client_major:-99}" -lt 23 ]; then
    export DOCKER_BUILDKIT=1
elif [ -x /usr/bin/docker ] && [ "$(/usr/bin/docker version --format '{{.Client.Version}}' \
    2>/dev/null | cut -d. -f1)" -lt 23 ] 2> /dev/null; then
    export DOCKER_BUILDKIT=1
    docker() { /usr/bin/docker "$@"; }
else
    export DOCKER_BUILDKIT=0
fi

if docker compose version > /dev/null 2>&1; then
    compose() { docker compose -p "$project" -f docker/compose.yaml "$@"; }
elif command -v docker-compose > /dev/null; then
    compose() { docker-compose -p "$project" -f docker/compose.yaml "$@"; }
else
    say "neither 'docker compose' nor docker-compose is installed" >&2
    exit 2
fi

start=$(date +%s)
if [ -z "${BASE_IMAGE:-}" ]; then
    if docker image inspect python:3.11-slim > /dev/null 2>&1 \
        || timeout 60 docker pull -q python:3.11-slim > /dev/null 2>&1; then
        BASE_IMAGE=python:3.11-slim
    else
        say "python:3.11-slim cannot be pulled: using a base built from Debian's packages"
        BASE_IMAGE=hopeplan-base:bookworm
        ca=()
        [ -s /etc/ssl/certs/ca-certificates.crt ] && ca=(--ca-bundle /etc/ssl/certs/ca-certificates.crt)
        docker/offline-base.sh --tag "$BASE_IMAGE" "${ca[@]}"
    fi
fi
export BASE_IMAGE
say "base image $BASE_IMAGE (DOCKER_BUILDKIT=$DOCKER_BUILDKIT)"
log=$(mktemp /tmp/hopeplan-docker-build.XXXXXX)
for target in runtime test; do
    tag=$([ "$target" = runtime ] && echo hopeplan:latest || echo hopeplan-tests:latest)
    if ! docker build -f docker/Dockerfile --build-arg BASE_IMAGE="$BASE_IMAGE" \
        --target "$target" -t "$tag" . > "$log" 2>&1; then
        tail -n 40 "$log" >&2
        say "FAILED: building the $target image (the whole log: $log)" >&2
        exit 1
    fi
done
rm -f "$log"
built=$(date +%s)
say "images built in $((built - start)) s"

cleanup() { compose --profile test down -v --remove-orphans > /dev/null 2>&1 || true; }
trap cleanup EXIT

# The service's ports on the host: any free ones (a service already on 8000 must not matter).
export HOPEPLAN_HOST_HTTP=127.0.0.1: HOPEPLAN_HOST_ZENOH=127.0.0.1:
compose up -d --no-build hopeplan > /dev/null
service=$(compose ps -q hopeplan)
health=starting
for _ in $(seq 240); do  # its health check: /healthz answers
    health=$(docker inspect -f '{{.State.Health.Status}}' "$service" 2> /dev/null) || health=gone
    [ "$health" = healthy ] && break
    sleep 0.5
done
if [ "$health" != healthy ]; then
    say "FAILED: the service is $health after 120 s" >&2
    docker logs --tail 40 "$service" >&2
    exit 1
fi
say "the service is healthy $(($(date +%s) - built)) s after its start"
code=0
compose --profile test run --rm --no-deps tests "$@" || code=$?
ran=$(date +%s)
say "the test runner exited with $code after $((ran - built)) s"

# What only the host can check; a failed check (the container gone, say) is reported, and the
# runner's code is not lost.
user=$(docker exec "$service" id -u 2> /dev/null) || user="unknown (the container is not running)"
if [ "$user" = 0 ] || ! [ "$user" -gt 0 ] 2> /dev/null; then
    say "FAILED: the service runs as uid $user" >&2
    code=1
else
    say "the service runs as uid $user"
fi
t0=$(date +%s%N)
docker stop -t 10 "$service" > /dev/null || true
took_ms=$((($(date +%s%N) - t0) / 1000000))
status=$(docker inspect -f '{{.State.ExitCode}}' "$service" 2> /dev/null) || status=unknown
if [ "$status" != 0 ] || ! docker logs "$service" 2>&1 | grep "Finished server process" > /dev/null; then
    say "FAILED: SIGTERM stopped the service with exit code $status after $took_ms ms" >&2
    docker logs --tail 20 "$service" >&2 || true
    code=1
else
    say "SIGTERM stopped the service cleanly (exit 0) in $took_ms ms"
fi
say "done in $(($(date +%s) - start)) s, exit code $code"
exit "$code"
