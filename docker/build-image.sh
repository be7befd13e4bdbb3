#!/usr/bin/env bash
# Build the commnav-swarm image (commnav-swarm:latest) that docker/compose.yaml runs.
#
#   docker/build-image.sh                         online: FROM python:3.11-slim, dependencies from the package index
#   docker/build-image.sh --offline [--make-base] no registry and no package index needed
#
# Offline, the package and every dependency are built into wheels on this host (`pip wheel`, with this host's pip
# configuration; the host's python3 must be 3.11 like the image's), copied into the build context and installed with
# `pip install --no-index`; the build runs with `--network none`. The base image is BASE_IMAGE (default
# commnav-base:bookworm): when the engine lacks it, it is imported (`docker import`) from
# $COMMNAV_BASE_CACHE/bookworm-python3.tar (default /var/cache/commnav-swarm/), which --make-base creates first if
# missing: `mmdebstrap --variant=minbase` of Debian bookworm with python3 and python3-venv (Python 3.11; the venv module
# brings pip along, as ensurepip's bundled wheel) from MIRROR (default http://deb.debian.org/debian). That needs
# mmdebstrap and the Debian mirror, not a container registry.
#
# Options: --offline, --make-base, --tag TAG (default latest), --mirror URL. Environment: DOCKER (the client, default
# docker; DOCKER_HOST selects the engine), PYTHON (default python3), BASE_IMAGE, COMMNAV_BASE_CACHE. The classic
# builder is used (DOCKER_BUILDKIT=0 unless set): BuildKit would try to pull its frontend.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
offline=0 make_base=0 tag=latest mirror=http://deb.debian.org/debian
while (($#)); do
  case $1 in
    --offline) offline=1 ;;
    --make-base) make_base=1 ;;
    --tag) tag=${2:?--tag needs a value}; shift ;;
    --mirror) mirror=${2:?--mirror needs a URL}; shift ;;
    -h | --help) sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'; exit 0 ;;
    *) echo "build-image.sh: unknown option $1 (see --help)" >&2; exit 2 ;;
  esac
  shift
done
docker=${DOCKER:-docker}
python=${PYTHON:-python3}
cache=${COMMNAV_BASE_CACHE:-/var/cache/commnav-swarm}
export DOCKER_BUILDKIT=${DOCKER_BUILDKIT:-0}

# A build context holding only what the image needs (not .venv, runs/ or certificates).
ctx=$(mktemp -d "${TMPDIR:-/tmp}/commnav-image.XXXXXX")
trap 'rm -rf "$ctx"' EXIT
mkdir -p "$ctx/docker/wheels"
tar -C "$root" --exclude=__pycache__ -cf - pyproject.toml README.md commnav_swarm cli docker/Dockerfile | tar -C "$ctx" -xf -

build_args=()
if ((offline)); then
  base=${BASE_IMAGE:-commnav-base:bookworm}
  if ! "$python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
    echo "build-image.sh: the wheels must match the image's Python 3.11; $python is $("$python" -V 2>&1)" >&2
    exit 1
  fi
  if ! "$docker" image inspect "$base" >/dev/null 2>&1; then
    tarball=$cache/bookworm-python3.tar
    if [[ ! -f $tarball ]]; then
      if ((!make_base)); then
        echo "build-image.sh: no base image $base and no $tarball; pass --make-base (mmdebstrap) or set BASE_IMAGE" >&2
        exit 1
      fi
      mkdir -p "$cache"
      mmdebstrap --quiet --format=tar --variant=minbase --include=python3,python3-venv \
        --dpkgopt='path-exclude=/usr/share/doc/*' --dpkgopt='path-include=/usr/share/doc/*/copyright' \
        --dpkgopt='path-exclude=/usr/share/man/*' --dpkgopt='path-exclude=/usr/share/locale/*' \
        bookworm "$tarball.partial" "$mirror"
      mv "$tarball.partial" "$tarball"
    fi
    "$docker" import --change 'CMD ["python3"]' "$tarball" "$base" >/dev/null
  fi
  # A fixed timestamp makes the project's wheel the same bytes for the same sources, so a rebuild hits the cache.
  SOURCE_DATE_EPOCH=${SOURCE_DATE_EPOCH:-$(git -C "$root" log -1 --format=%ct 2>/dev/null || echo 315532800)} \
    "$python" -m pip wheel --quiet --disable-pip-version-check --wheel-dir "$ctx/docker/wheels" "$ctx[dask]"
  build_args+=(--network none --build-arg "BASE_IMAGE=$base")
elif [[ -n ${BASE_IMAGE:-} ]]; then
  build_args+=(--build-arg "BASE_IMAGE=$BASE_IMAGE")
fi
"$docker" build --quiet "${build_args[@]}" -f "$ctx/docker/Dockerfile" -t "commnav-swarm:$tag" "$ctx" >/dev/null
if ((offline)); then echo "built commnav-swarm:$tag offline (base $base, wheels from this host)"; else echo "built commnav-swarm:$tag"; fi
