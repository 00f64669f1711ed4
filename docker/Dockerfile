# hopeplan planning service: REST on 8000, Zenoh (peer) on 7447, in one process.
# Build from the repository root:  docker build -f docker/Dockerfile -t hopeplan .
# Without the public registry (or behind a TLS-inspecting proxy), build a base from Debian's
# packages first and name it:  docker/offline-base.sh --ca-bundle /etc/ssl/certs/ca-certificates.crt
#   docker build -f docker/Dockerfile --build-arg BASE_IMAGE=hopeplan-base:bookworm -t hopeplan .
ARG BASE_IMAGE=python:3.11-slim

FROM ${BASE_IMAGE} AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md* ./
COPY planner ./planner
COPY service ./service
COPY clients ./clients
# Installed with its bytecode compiled: the container is up in a few seconds, not ten.
RUN python -m venv /opt/hopeplan \
    && /opt/hopeplan/bin/pip install '.[service]' \
    && /opt/hopeplan/bin/python -c "import planner, service.app, zenoh"

# The test runner of docker/compose.yaml: the service tests against the running service.
FROM build AS test
COPY tests ./tests
COPY docker ./docker
COPY .ci ./.ci
COPY .dockerignore ./
RUN /opt/hopeplan/bin/pip install -e '.[test]'
ENV PATH=/opt/hopeplan/bin:$PATH
CMD ["python", "-m", "pytest", "-q", "-p", "no:cacheprovider", "tests/service"]

# SUMO as a client of the service (compose's `sumo`): `hopeplan sumo` with the SUMO bridge.
FROM build AS sumo
# SUMO's wheels link the X11 and GL libraries even without its GUI (versions: the base's).
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends libx11-6 libxext6 libxrender1 libgl1 libatomic1 \
    && rm -rf /var/lib/apt/lists/* \
    && /opt/hopeplan/bin/pip install '.[sumo]'
ENV PATH=/opt/hopeplan/bin:$PATH
CMD ["hopeplan", "sumo", "crest", "--transport", "zenoh", "--zenoh-connect", "tcp/hopeplan:7447"]

# The service image (the default target: keep it last).
FROM ${BASE_IMAGE} AS runtime
ENV PATH=/opt/hopeplan/bin:$PATH PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1
# A user of its own, not a system account (those have ids below 1000), with no home.
RUN groupadd --gid 10001 hopeplan \
    && useradd --uid 10001 --gid 10001 --no-create-home --home-dir /nonexistent \
       --shell /usr/sbin/nologin hopeplan
COPY --from=build /opt/hopeplan /opt/hopeplan
USER 10001:10001
EXPOSE 8000 7447
HEALTHCHECK --interval=5s --timeout=3s --start-period=60s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2).status != 200)"]
CMD ["hopeplan", "serve", "--host", "0.0.0.0", "--port", "8000", "--zenoh-listen", "tcp/0.0.0.0:7447"]
