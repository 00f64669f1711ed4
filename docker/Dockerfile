# hopeplan planning service: REST on 8000, Zenoh (peer) on 7447, in one process.
# Build from the repository root:  docker build -f docker/Dockerfile -t hopeplan .

FROM python:3.11-slim AS build
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md* ./
COPY planner ./planner
COPY service ./service
COPY clients ./clients
RUN python -m venv /opt/hopeplan \
    && /opt/hopeplan/bin/pip install --no-compile '.[service]' \
    && /opt/hopeplan/bin/python -c "import planner, service.app, zenoh"

# The test runner of docker/compose.yaml: the service tests against the running service.
FROM build AS test
COPY tests ./tests
COPY docker ./docker
RUN /opt/hopeplan/bin/pip install --no-compile -e '.[dev]'
ENV PATH=/opt/hopeplan/bin:$PATH
CMD ["python", "-m", "pytest", "-q", "tests/service"]

# The service image (the default target: keep it last).
FROM python:3.11-slim AS runtime
ENV PATH=/opt/hopeplan/bin:$PATH PYTHONUNBUFFERED=1 PYTHONDONTWRITEBYTECODE=1
RUN groupadd --system --gid 10001 hopeplan \
    && useradd --system --uid 10001 --gid 10001 --no-create-home hopeplan
COPY --from=build /opt/hopeplan /opt/hopeplan
USER 10001:10001
EXPOSE 8000 7447
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=2).status != 200)"]
CMD ["hopeplan", "serve", "--host", "0.0.0.0", "--port", "8000", "--zenoh-listen", "tcp/0.0.0.0:7447"]
