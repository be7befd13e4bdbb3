# syntax=docker/dockerfile:1
# One image for every role: `commnav router`, `commnav node world|channel|base|robot|recorder`, `commnav up`, ...
# Build from the repository root:  docker build -f docker/Dockerfile -t commnav-swarm .
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    COMMNAV_HEALTH_FILE=/tmp/commnav.health

RUN groupadd --system --gid 10001 commnav \
 && useradd --system --uid 10001 --gid commnav --home-dir /home/commnav --create-home --shell /usr/sbin/nologin commnav

WORKDIR /opt/commnav-swarm
COPY pyproject.toml README.md ./
COPY commnav_swarm ./commnav_swarm
COPY cli ./cli
# Installed as the README installs it (pip, from the project directory); not editable inside an image.
RUN pip install --no-cache-dir .

USER 10001:10001
WORKDIR /home/commnav
EXPOSE 7447/tcp
# A node or router refreshes its heartbeat file while its Zenoh session is open.
HEALTHCHECK --interval=5s --timeout=3s --start-period=30s --retries=3 CMD ["commnav", "health"]
ENTRYPOINT ["commnav"]
CMD ["--help"]
