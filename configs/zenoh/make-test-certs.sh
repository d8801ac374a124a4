#!/bin/sh
# Test certificates for the ground link's mutual TLS: a CA, the robot's server certificate
# (SAN localhost and 127.0.0.1, so a client connecting to either verifies it) and one client
# certificate per ground user, whose common name is the subject the ACL matches
# (access_control.subjects[].cert_common_names).
#
#   configs/zenoh/make-test-certs.sh OUT_DIR [ROBOT_CN [CLIENT_CN ...]]
#   configs/zenoh/make-test-certs.sh /tmp/zcerts chatpm-1 gcs viewer
#
# For tests and the bench only: keys are unencrypted and the CA lives beside them. For a robot,
# keep the CA key off the robot and issue certificates from your own PKI.
set -eu
out=${1:?usage: make-test-certs.sh OUT_DIR [ROBOT_CN [CLIENT_CN ...]]}
robot=${2:-chatpm-1}
[ $# -ge 2 ] && shift 2 || shift $#
[ $# -eq 0 ] && set -- gcs viewer
days=30
mkdir -p "$out"
cd "$out"
openssl req -x509 -newkey rsa:2048 -nodes -days "$days" -subj "/CN=chatpm-test-ca" \
    -keyout ca.key -out ca.pem 2>/dev/null
issue() {  # NAME CN EXT
    openssl req -newkey rsa:2048 -nodes -subj "/CN=$2" -keyout "$1.key" -out "$1.csr" \
        2>/dev/null
    printf '%s\n' "$3" > "$1.ext"
    openssl x509 -req -in "$1.csr" -CA ca.pem -CAkey ca.key -CAcreateserial -days "$days" \
        -extfile "$1.ext" -out "$1.pem" 2>/dev/null
    rm -f "$1.csr" "$1.ext"
}
issue robot "$robot" "subjectAltName=DNS:localhost,IP:127.0.0.1
extendedKeyUsage=serverAuth,clientAuth"
for cn in "$@"; do
    issue "$cn" "$cn" "subjectAltName=DNS:$cn
extendedKeyUsage=clientAuth"
done
rm -f ca.srl
chmod 600 ./*.key
echo "wrote $out: ca.pem, robot.pem/.key (CN $robot), $(printf '%s.pem ' "$@")"
