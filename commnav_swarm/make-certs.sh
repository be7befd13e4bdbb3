#!/usr/bin/env bash
# Development PKI for a secure commnav swarm: one CA and one certificate per node (EC P-256, PKCS#8 keys).
#
#   docker/secure/make-certs.sh OUT_DIR [ROBOTS=4] [EXTRA_ROUTER_SAN]     (also: commnav secure-config)
#
# The router's certificate names every way clients reach it (IP:127.0.0.1, DNS:localhost, DNS:router, plus the
# optional EXTRA_ROUTER_SAN such as IP:10.0.0.5): TLS checks the endpoint host against the subjectAltName. Each node's
# certificate carries its identity in the common name (world, channel, base, recorder, robot-0, robot-1, ...): that
# is what the router's access control matches. Keys are written 0600 and owned by whoever runs this; with
# KEY_OWNER=UID[:GID] (e.g. 10001:10001, the image's user, for docker/secure/compose.secure.yaml; needs root) every
# node's key is given to that user instead, still 0600 — except ca.key, which never leaves its owner. For development
# only: keep a real CA offline. (`commnav up --secure` and `commnav secure-config --make-certs` delete ca.key once the
# certificates are made; this script keeps it, so that it can sign more certificates into the same folder.)
set -euo pipefail
out=${1:?usage: make-certs.sh OUT_DIR [ROBOTS] [EXTRA_ROUTER_SAN]}
robots=${2:-4}
extra_san=${3:-}
mkdir -p "$out"
cd "$out"
umask 077

key() { openssl ecparam -name prime256v1 -genkey -noout -out "$1.sec1.key" 2>/dev/null
        openssl pkcs8 -topk8 -nocrypt -in "$1.sec1.key" -out "$1.key"; rm -f "$1.sec1.key"; }

if [[ -f ca.crt && ! -f ca.key ]]; then
  echo "make-certs.sh: $out has ca.crt but no ca.key to sign with; use a fresh folder" >&2
  exit 1
fi
if [[ ! -f ca.crt ]]; then
  key ca
  openssl req -x509 -new -key ca.key -sha256 -days 3650 -subj "/CN=commnav-dev-ca" -out ca.crt \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
fi

leaf() {  # name common-name extended-key-usage subject-alt-name
  key "$1"
  openssl req -new -key "$1.key" -subj "/CN=$2" -out "$1.csr" 2>/dev/null
  { echo "basicConstraints=CA:FALSE"; echo "keyUsage=critical,digitalSignature,keyEncipherment"
    echo "extendedKeyUsage=$3"; [[ -n $4 ]] && echo "subjectAltName=$4"; } > "$1.ext"
  openssl x509 -req -in "$1.csr" -CA ca.crt -CAkey ca.key -CAcreateserial -days 825 -sha256 -extfile "$1.ext" \
    -out "$1.crt" 2>/dev/null
  rm -f "$1.csr" "$1.ext"
}

leaf router router serverAuth,clientAuth "IP:127.0.0.1,DNS:localhost,DNS:router${extra_san:+,$extra_san}"
for node in world channel base recorder supervisor; do leaf "$node" "$node" clientAuth "DNS:$node"; done
for ((j = 0; j < robots; j++)); do leaf "robot-$j" "robot-$j" clientAuth "DNS:robot-$j"; done
chmod 0644 ./*.crt
if [[ -n ${KEY_OWNER:-} ]]; then
  chown "$KEY_OWNER" router.key world.key channel.key base.key recorder.key supervisor.key robot-*.key
fi
echo "wrote a CA and $((6 + robots)) certificates to $out"
