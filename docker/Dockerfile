# One image for every role: `commnav router`, `commnav node world|channel|base|robot|recorder`, `commnav up`, ...
#
#   docker/build-image.sh              # online: python:3.11-slim, dependencies from the package index
#   docker/build-image.sh --offline    # no registry, no index: a local Debian base and wheels built on the host
#
# (or `docker build -f docker/Dockerfile -t commnav-swarm .` from the repository root). No `# syntax=` line: the
# Dockerfile needs no BuildKit frontend image, so it builds where nothing can be pulled (DOCKER_BUILDKIT=0 or not).
#
# BASE_IMAGE needs python3 (3.11) with the venv module (ensurepip); the official image has it, and the offline base
# (Debian bookworm minbase + python3 + python3-venv, made by build-image.sh with mmdebstrap) too. If docker/wheels/
# holds wheels, the package and every dependency come from there with `pip install --no-index`; otherwise pip
# installs the project directory from the package index.
ARG BASE_IMAGE=python:3.11-slim

FROM ${BASE_IMAGE} AS install
ENV PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1
WORKDIR /src
COPY pyproject.toml README.md ./
COPY commnav_swarm ./commnav_swarm
COPY cli ./cli
COPY docker/wheels ./wheels
# Installed as the README installs it (pip, from the project directory or its wheel); not editable inside an image.
# With the [dask] extra, so the image also runs a sweep's Dask scheduler and workers (docker/dask/compose.yaml).
RUN python3 -m venv /opt/venv \
 && if ls wheels/*.whl >/dev/null 2>&1; then \
      /opt/venv/bin/pip install --no-index --find-links wheels 'commnav-swarm[dask]'; \
    else \
      /opt/venv/bin/pip install '.[dask]'; \
    fi \
 && /opt/venv/bin/commnav --help >/dev/null

FROM ${BASE_IMAGE}
ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PATH=/opt/venv/bin:$PATH \
    COMMNAV_HEALTH_FILE=/tmp/commnav.health

# A fresh named volume takes the owner of its mount point: without /data owned by uid 10001 the recorder cannot write
# /data/run.mcap into the compose file's `runs` volume.
RUN groupadd --system --gid 10001 commnav \
 && useradd --system --uid 10001 --gid commnav --home-dir /home/commnav --create-home --shell /usr/sbin/nologin commnav \
 && mkdir -p /data \
 && chown 10001:10001 /data
COPY --from=install /opt/venv /opt/venv

USER 10001:10001
WORKDIR /home/commnav
EXPOSE 7447/tcp
# A node or router refreshes its heartbeat file while its Zenoh session is open.
HEALTHCHECK --interval=5s --timeout=10s --start-period=30s --retries=3 CMD ["commnav", "health"]
ENTRYPOINT ["commnav"]
CMD ["--help"]
