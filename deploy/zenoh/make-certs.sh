#!/usr/bin/env bash
# Makes a fleet's TLS material with openssl: a fleet CA, one certificate per robot
# (CN robot-<id>, used by that robot's agent and gateway), operator certificates
# (CN operator-<name>, may send goals and the fleet e-stop) and observer certificates
# (CN observer-<name>, may only listen), and the matching Zenoh configuration with
# mutual TLS and access control (peer-mtls.json5 filled in for exactly these names).
#
#   deploy/zenoh/make-certs.sh OUT_DIR ROBOT_ID... [--operator NAME]... [--observer NAME]...
#                              [--interface IFACE] [--days N]
#
# OUT_DIR gets: ca.pem ca.key (keep ca.key off the robots), robot-<id>.pem/.key,
# operator-<name>.pem/.key, observer-<name>.pem/.key, zenoh-mtls.json5. An existing
# ca.pem/ca.key in OUT_DIR is reused, so robots can be added later (re-run with the
# whole list: the ACL is regenerated; copy the new zenoh-mtls.json5 to every robot).
# On a robot: /etc/tubefleet/tls/{ca.pem,robot.pem,robot.key} (deploy/install.sh --tls-dir).
set -euo pipefail
usage() { sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 2; }
[[ $# -ge 2 ]] || usage
OUT=$1; shift
ROBOTS=(); OPERATORS=(); OBSERVERS=(); IFACE=wlan0; DAYS=825
while [[ $# -gt 0 ]]; do
  case "$1" in
    --operator) OPERATORS+=("$2"); shift 2 ;;
    --observer) OBSERVERS+=("$2"); shift 2 ;;
    --interface) IFACE=$2; shift 2 ;;
    --days) DAYS=$2; shift 2 ;;
    -h|--help) usage ;;
    *) [[ "$1" =~ ^[0-9]+$ ]] || { echo "make-certs: robot ids are numbers, got '$1'" >&2; exit 2; }
       ROBOTS+=("$1"); shift ;;
  esac
done
[[ ${#ROBOTS[@]} -gt 0 ]] || { echo "make-certs: no robot ids" >&2; exit 2; }
command -v openssl >/dev/null || { echo "make-certs: openssl missing (apt-get install openssl)" >&2; exit 1; }
mkdir -p "$OUT"
umask 077

if [[ ! -f "$OUT/ca.key" ]]; then
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$OUT/ca.key" 2>/dev/null
  openssl req -x509 -new -key "$OUT/ca.key" -sha256 -days "$DAYS" -subj "/CN=tubefleet fleet CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$OUT/ca.pem"
fi

leaf() { # CN
  local cn=$1 ext
  ext=$(mktemp)
  printf 'basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth,clientAuth\nsubjectAltName=DNS:%s\n' "$cn" >"$ext"
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$OUT/$cn.key" 2>/dev/null
  openssl req -new -key "$OUT/$cn.key" -subj "/CN=$cn" -out "$OUT/$cn.csr"
  openssl x509 -req -in "$OUT/$cn.csr" -CA "$OUT/ca.pem" -CAkey "$OUT/ca.key" -CAcreateserial \
    -sha256 -days "$DAYS" -extfile "$ext" -out "$OUT/$cn.pem" 2>/dev/null
  rm -f "$OUT/$cn.csr" "$ext"
  echo "make-certs: $OUT/$cn.pem"
}
for r in "${ROBOTS[@]}"; do leaf "robot-$r"; done
for o in "${OPERATORS[@]}"; do leaf "operator-$o"; done
for o in "${OBSERVERS[@]}"; do leaf "observer-$o"; done
chmod 644 "$OUT"/*.pem

# Zenoh configuration: peer-mtls.json5 with this fleet's names.
q() { local out="" x; for x in "$@"; do out+="\"$x\", "; done; echo "${out%, }"; }
ROBOT_CNS=(); for r in "${ROBOTS[@]}"; do ROBOT_CNS+=("robot-$r"); done
OP_CNS=(); for o in "${OPERATORS[@]}"; do OP_CNS+=("operator-$o"); done
OBS_CNS=(); for o in "${OBSERVERS[@]}"; do OBS_CNS+=("observer-$o"); done
# Per-robot rules: robot-<id> may publish only under its own id.
RULES=""; SUBJECTS=""; POLICIES=""
for r in "${ROBOTS[@]}"; do
  RULES+="      { id: \"robot-$r-publishes\", permission: \"allow\", flows: [\"ingress\"], messages: [\"put\", \"delete\"], key_exprs: [\"tubefleet/*/$r/plan\", \"tubefleet/*/$r/status\", \"tubefleet/*/$r/cmd\", \"tubefleet/*/$r/odom\", \"tubefleet/*/$r/truth\"] },
      { id: \"robot-$r-token\", permission: \"allow\", flows: [\"ingress\"], messages: [\"liveliness_token\"], key_exprs: [\"tubefleet/*/alive/$r\"] },
"
  SUBJECTS+="      { id: \"robot-$r\", cert_common_names: [\"robot-$r\"] },
"
  POLICIES+="      { id: \"robot-$r\", rules: [\"robot-$r-publishes\", \"robot-$r-token\"], subjects: [\"robot-$r\"] },
"
done
TEMPLATE="$(dirname "$0")/peer-mtls.json5"
python3 - "$TEMPLATE" "$OUT/zenoh-mtls.json5" "$IFACE" "$(q "${ROBOT_CNS[@]}")" \
  "$(q "${OP_CNS[@]+"${OP_CNS[@]}"}")" "$(q "${OBS_CNS[@]+"${OBS_CNS[@]}"}")" "$RULES" "$SUBJECTS" "$POLICIES" <<'PY'
import re, sys
src, dst, iface, robots, ops, obs, rules, subjects, policies = sys.argv[1:]
s = open(src).read()
def sub(marker, text):
    global s
    pat = re.compile(r"^(\s*// @" + marker + r"-begin\n).*?^(\s*// @" + marker + r"-end\n)", re.M | re.S)
    if not pat.search(s):
        sys.exit(f"make-certs: markers @{marker}-begin/-end missing in {src}")
    s = pat.sub(lambda m: m.group(1) + text + m.group(2), s)
# Names of the generic subjects.
def names(line_marker, cns):
    global s
    pat = re.compile(r"^(\s*)cert_common_names: \[.*\], // @" + line_marker + r"$", re.M)
    if not pat.search(s):
        sys.exit(f"make-certs: marker @{line_marker} missing in {src}")
    if cns:
        s = pat.sub(lambda m: f"{m.group(1)}cert_common_names: [{cns}], // @{line_marker}", s)
    else:  # no such certificates: a name no certificate carries
        s = pat.sub(lambda m: f"{m.group(1)}cert_common_names: [\"(none)\"], // @{line_marker}", s)
names("members", robots)
names("operators", ops)
names("observers", obs)
sub("per-robot-rules", rules)
sub("per-robot-subjects", subjects)
sub("per-robot-policies", policies)
s = re.sub(r'interface: "[^"]*", // @interface', f'interface: "{iface}", // @interface', s)
open(dst, "w").write(s)
PY
chmod 644 "$OUT/zenoh-mtls.json5"
echo "make-certs: $OUT/zenoh-mtls.json5 (members: ${ROBOT_CNS[*]}${OP_CNS[*]:+; operators: ${OP_CNS[*]}}${OBS_CNS[*]:+; observers: ${OBS_CNS[*]}})"
