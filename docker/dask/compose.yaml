# A Dask cluster for `commnav sweep` and `commnav paper` from the project image: one scheduler and a worker service
# that scales (each worker container runs COMMNAV_DASK_PROCESSES single-threaded worker processes, default 1):
#
#   docker compose -f docker/dask/compose.yaml up -d --scale worker=4
#   commnav sweep --scenario fig4 --vary channel.rician_k=0,2,16 --runs 20 \
#       --executor dask --scheduler tcp://localhost:8786 --out sweep-k/
#   docker compose -f docker/dask/compose.yaml down
#
# The sweep's client (the `commnav sweep` process) saves the runs and writes results.csv on its own machine; it needs
# the same commnav-swarm as the image (`pip install '.[dask]'` from the same checkout) because the workers run the
# functions it sends by name. One thread per worker process: a run is Python-bound, so threads would share one core.
# Workers by hand on other machines: `DASK_CONFIG=docker/dask/dask.yaml dask worker tcp://HOST:8786 --nthreads 1`
# (dask.yaml keeps the runs at full speed: see there). The image's entrypoint is `commnav`; here it is `dask`, and the
# image's `commnav health` check (for Zenoh nodes) is replaced.

x-dask: &dask
  image: commnav-swarm:${COMMNAV_TAG:-latest}
  build:
    context: ../..
    dockerfile: docker/Dockerfile
  entrypoint: ["dask"]
  volumes:
    - ./dask.yaml:/etc/dask/commnav.yaml:ro  # read by every dask process (why: see the file)
  read_only: true
  tmpfs:
    - /tmp
  cap_drop:
    - ALL
  security_opt:
    - no-new-privileges:true
  restart: "no"

services:
  scheduler:
    <<: *dask
    command: ["scheduler", "--port", "8786", "--no-dashboard"]
    ports:
      - "${COMMNAV_DASK_PORT:-8786}:8786/tcp"
    healthcheck:
      test: ["CMD", "python3", "-c", "import socket; socket.create_connection(('127.0.0.1', 8786), 2)"]
      interval: 5s
      timeout: 5s
      retries: 3
      start_period: 10s

  worker:
    <<: *dask
    command:
      - worker
      - tcp://scheduler:8786
      - --nworkers
      - "${COMMNAV_DASK_PROCESSES:-1}"
      - --nthreads
      - "1"
      - --no-dashboard
      - --local-directory
      - /tmp
    healthcheck:
      disable: true
    depends_on:
      scheduler:
        condition: service_healthy
