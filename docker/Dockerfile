# syntax=docker/dockerfile:1
# gridswarm: one image for every service of docker-compose.yml (router, coordinator, recorder, agents, viewer,
# bridge). Build from the repository root: docker build -f docker/Dockerfile -t gridswarm .

FROM python:3.11-slim-bookworm AS wheel
WORKDIR /src
COPY pyproject.toml README.md ./
COPY gridswarm gridswarm
COPY agents agents
COPY coordinator coordinator
COPY hardware hardware
COPY scenarios scenarios
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM python:3.11-slim-bookworm
# iproute2: tc for the netem profile; util-linux (in the base) brings setpriv for dropping root.
RUN apt-get update \
    && apt-get install -y --no-install-recommends iproute2 \
    && rm -rf /var/lib/apt/lists/*
RUN useradd --create-home --uid 10001 --user-group --groups dialout gridswarm \
    && mkdir /data && chown gridswarm:gridswarm /data
# EXTRAS, e.g. "[view]", adds optional dependency groups of the package.
ARG EXTRAS=""
COPY --from=wheel /wheels /wheels
RUN pip install --no-cache-dir "$(ls /wheels/gridswarm-*.whl)${EXTRAS}" && rm -rf /wheels
COPY --chmod=0755 docker/entrypoint.sh /usr/local/bin/gridswarm-entrypoint
COPY --chmod=0755 docker/healthcheck.py /usr/local/bin/gridswarm-healthcheck

ENV PYTHONUNBUFFERED=1 \
    GRIDSWARM_SCENARIO=demo
USER gridswarm
WORKDIR /home/gridswarm
EXPOSE 7447 9090 9876
# Healthy while the Zenoh router ($GRIDSWARM_ROUTER, default tcp/127.0.0.1:7447) accepts connections.
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --start-interval=1s --retries=3 \
    CMD ["gridswarm-healthcheck"]
ENTRYPOINT ["gridswarm-entrypoint"]
# Without a command the container runs the demo swarm inside itself (peer mode on loopback).
CMD ["gridswarm", "demo", "--out", "/data/demo"]
