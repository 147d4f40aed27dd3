# gridswarm: the images of docker-compose.yml. Build from the repository root:
#   docker build -f docker/Dockerfile -t gridswarm .                                   # router, coordinator,
#                                                                                      # recorder, agents, bridge
#   docker build -f docker/Dockerfile --build-arg EXTRAS=view -t gridswarm-viewer .    # + the Rerun viewer
# Portable to Docker Engine 20.10 and newer, with the classic builder or BuildKit: no `# syntax=` line (a frontend
# pulled from a registry), no options of newer engines (HEALTHCHECK --start-interval, COPY --chmod). BASE names
# the base image; with no registry reachable, docker/stand-in/make-base.sh makes one from Debian packages.
ARG BASE=python:3.11-slim-bookworm

FROM ${BASE} AS wheel
WORKDIR /src
COPY pyproject.toml setup.py README.md ./
COPY gridswarm gridswarm
COPY agents agents
COPY coordinator coordinator
COPY hardware hardware
COPY scenarios scenarios
RUN pip wheel --no-cache-dir --no-deps --wheel-dir /wheels .

FROM ${BASE}
# iproute2: tc for the netem profile; util-linux (in the base) brings setpriv for dropping root.
RUN apt-get update \
    && apt-get install -y --no-install-recommends iproute2 \
    && apt-get clean && rm -rf /var/lib/apt/lists/*
RUN useradd --create-home --uid 10001 --user-group --groups dialout gridswarm \
    && mkdir /data && chown gridswarm:gridswarm /data
# The dependencies first, from pyproject.toml alone: a change to the code reuses these layers. The packages' own
# test suites (numpy, scipy, networkx: ~60 MB) are no part of a runtime.
COPY pyproject.toml docker/requirements.py /tmp/deps/
RUN python3 /tmp/deps/requirements.py /tmp/deps/pyproject.toml > /tmp/deps/core.txt \
    && pip install --no-cache-dir -r /tmp/deps/core.txt \
    && find /usr/local/lib/python3*/site-packages -mindepth 2 -type d -name tests -prune -exec rm -rf {} +
# EXTRAS: optional dependency groups of the package, comma-separated (view, report, thesis, all); none by default,
# so a runtime image holds only what the router, coordinator, recorder and agents import. An image with extras
# shares every layer above with the runtime image.
ARG EXTRAS=""
RUN if [ -n "$EXTRAS" ]; then \
        python3 /tmp/deps/requirements.py /tmp/deps/pyproject.toml "$EXTRAS" > /tmp/deps/extras.txt \
        && pip install --no-cache-dir -r /tmp/deps/extras.txt; \
    fi \
    && rm -rf /tmp/deps
COPY --from=wheel /wheels /wheels
RUN pip install --no-cache-dir --no-deps /wheels/gridswarm-*.whl && rm -rf /wheels
COPY docker/entrypoint.sh /usr/local/bin/gridswarm-entrypoint
COPY docker/healthcheck.py /usr/local/bin/gridswarm-healthcheck
RUN chmod 0755 /usr/local/bin/gridswarm-entrypoint /usr/local/bin/gridswarm-healthcheck

ENV PYTHONUNBUFFERED=1 \
    GRIDSWARM_SCENARIO=demo
LABEL org.opencontainers.image.title="gridswarm" \
      io.gridswarm.extras="${EXTRAS}"
USER gridswarm
WORKDIR /home/gridswarm
EXPOSE 7447 9090 9876
# Healthy while the Zenoh router ($GRIDSWARM_ROUTER, default tcp/127.0.0.1:7447) accepts connections.
HEALTHCHECK --interval=10s --timeout=10s --start-period=60s --retries=3 \
    CMD ["gridswarm-healthcheck"]
ENTRYPOINT ["gridswarm-entrypoint"]
# Without a command the container runs the demo swarm inside itself (peer mode on loopback).
CMD ["gridswarm", "demo", "--out", "/data/demo"]
