#!/usr/bin/env bash
# make test-compose: run the container stacks, not only parse them.
#
# Builds the image from deploy/Dockerfile, brings up docker-compose.yml, and from the host watches
# the session until it has settled (every service alive and reporting, the robot engaged, no fault
# status) and then for 20 s of steady state while the operator draws its square: no fault status
# and no fault counter rising, confirmed by `teleop status --expect` (teleop/compose_check.py).
# Then the same for deploy/compose.secure.yml (TLS, passwords, ACL), plus a client without
# credentials that the router must refuse. `docker-compose down` after each, and on any exit (trap).
# Where it cannot run (no docker and not root with apt-get) it says why and exits 0; as root with
# apt-get it installs Debian's docker.io / docker-compose, starts dockerd if none answers (and
# stops that one after, by its PID), and any failure is an error naming the phase that failed.
# Prints the time of each phase and the load. Kept between runs: the base image, the project
# image's layers (a changed requirements.lock rebuilds the dependencies), debootstrap's packages.
# No image registry reachable: the base image is made from the machine's Debian mirror
# (deploy/make_base_image.sh) and the router runs from our image (deploy/compose.router-image.yml).
set -euo pipefail
cd "$(dirname "$0")/.."
t0=$(date +%s)
PY=${PY:-.venv/bin/python}
out=out/test-compose
mkdir -p "$out"
project=teleop-test-compose
export DOCKER_HOST=${DOCKER_HOST:-unix:///var/run/docker.sock}
export TELEOP_BASE_CACHE=${TELEOP_BASE_CACHE:-/var/cache/armband-teleop/debootstrap}

load() { cut -d' ' -f1-3 /proc/loadavg; }
say() { echo "test-compose [$(($(date +%s) - t0)) s]: $*"; }
skip() { echo "test-compose: SKIPPED, $*"; result=skipped; exit 0; }
fail() { echo "test-compose: FAILED in phase '${phase:-start}': $*" >&2; exit 1; }
root() { [ "$(id -u)" = 0 ]; }
can_apt() { root && command -v apt-get >/dev/null; }
apt_install() {
  say "installing $* from Debian's packages"
  apt-get update -qq || fail "apt-get update"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null || fail "apt-get install $*"
}
daemon_up() { docker info >/dev/null 2>&1; }

# Phases: each one's time, printed at the end (and which one failed).
phase="" phase_t0=0 phases=() result=passed
end_phase() {
  [ -n "$phase" ] && phases+=("$phase $(($(date +%s) - phase_t0)) s")
  return 0
}
begin() {
  end_phase
  phase=$1 phase_t0=$(date +%s)
  say "$1 (load $(load))"
}

dockerd_pid=""
up_files=()
cleanup() {
  local rc=$?
  trap - EXIT INT TERM
  end_phase
  for files in "${up_files[@]}"; do
    # shellcheck disable=SC2086
    docker-compose $files down -t 5 >/dev/null 2>&1 || echo "test-compose: docker-compose $files down failed" >&2
    say "took down ${files%% -f*}"
  done
  if [ -n "$dockerd_pid" ]; then
    kill "$dockerd_pid" 2>/dev/null || true
    for _ in $(seq 60); do kill -0 "$dockerd_pid" 2>/dev/null || break; sleep 0.5; done
    kill -0 "$dockerd_pid" 2>/dev/null && kill -9 "$dockerd_pid" 2>/dev/null || true
    say "stopped the dockerd this run started (pid $dockerd_pid)"
    rmdir /sys/fs/cgroup/*/"$project" 2>/dev/null || true # the cgroups it made for its containers
  fi
  echo "test-compose: phases: $(IFS=';'; echo "${phases[*]}" | sed 's/;/; /g')"
  echo "test-compose: $([ $rc = 0 ] && echo $result || echo "FAILED (in phase '$phase')") in" \
    "$(($(date +%s) - t0)) s; load at the end $(load)"
  exit $rc
}
trap cleanup EXIT
trap 'exit 130' INT # so that the EXIT trap takes the stacks down on ^C or a CI's kill
trap 'exit 143' TERM

# -- docker and docker-compose ----------------------------------------------------------------------
begin tools
need=()
command -v docker >/dev/null || need+=(docker.io)
daemon_up || command -v dockerd >/dev/null || need+=(docker.io)
command -v docker-compose >/dev/null || need+=(docker-compose)
if [ ${#need[@]} -gt 0 ]; then
  can_apt || skip "needs ${need[*]} (as root with apt-get this installs them)"
  apt_install $(printf '%s\n' "${need[@]}" | sort -u)
fi

# Image names, the real-time budget, free host ports (other stacks, teleop up's on 7447 or a web
# viewer on 9090, may run beside this one).
envs=$($PY -m teleop.compose_check --env) || fail "$PY -m teleop.compose_check --env (make venv?)"
eval "$envs"

# The dockerd started here puts its containers in a CPU cgroup of their own (cgroup v1), weighed
# as one session while the image builds, and while the stack runs as teleop up's services (each a
# session, an autogroup, of its own) rather than all seven as one; with the real-time budget of
# deploy/compose.realtime.yml where the kernel schedules real-time groups.
cg=/sys/fs/cgroup/cpu/$project
cg_weigh() { [ ! -d "$cg" ] || echo "$1" >"$cg/cpu.shares"; }
realtime=()
begin dockerd
if daemon_up; then
  say "using the docker daemon already running at $DOCKER_HOST (not stopped after)"
else
  root || skip "no docker daemon reachable at $DOCKER_HOST, and only root may start one"
  flags=()
  if [ -w /sys/fs/cgroup/cpu/cpu.shares ]; then
    mkdir -p "$cg"
    flags+=(--cgroup-parent="/$project")
    if [ -e /sys/fs/cgroup/cpu/cpu.rt_runtime_us ]; then
      flags+=(--cpu-rt-runtime="$realtime_us")
      realtime=(-f deploy/compose.realtime.yml)
    fi
  fi
  dockerd "${flags[@]}" >"$out/dockerd.log" 2>&1 &
  dockerd_pid=$!
  for _ in $(seq 120); do
    daemon_up && break
    kill -0 "$dockerd_pid" 2>/dev/null || { dockerd_pid=""; break; }
    sleep 0.5
  done
  daemon_up || { tail -n 20 "$out/dockerd.log" >&2; fail "dockerd did not start ($out/dockerd.log)"; }
  say "started dockerd (pid $dockerd_pid) ${flags[*]}"
fi

# -- images ----------------------------------------------------------------------------------------
have_or_pull() { docker image inspect "$1" >/dev/null 2>&1 || timeout 60 docker pull -q "$1" >/dev/null 2>&1; }
begin "base image"
base=$(sed -n 's/^ARG BASE=//p' deploy/Dockerfile)
if ! have_or_pull "$base"; then
  say "$base cannot be pulled: a base image from the Debian mirror"
  base=armband-teleop-base:bookworm
  command -v debootstrap >/dev/null || { can_apt || fail "needs debootstrap for $base"; apt_install debootstrap; }
  deploy/make_base_image.sh "$base" || fail "deploy/make_base_image.sh $base"
fi
router_override=()
if ! have_or_pull "$router_image"; then
  say "$router_image cannot be pulled: the router runs as teleop router from $image"
  router_override=(-f deploy/compose.router-image.yml)
fi
begin build
old=$(docker image inspect -f '{{.Id}}' "$image" 2>/dev/null || true)
cg_weigh 1024 # a niced build in a session of its own weighs so much
nice -n 5 docker build -q --network host --build-arg BASE="$base" -t "$image" -f deploy/Dockerfile . >"$out/build.log" 2>&1 \
  || { tail -n 30 "$out/build.log" >&2; fail "docker build ($out/build.log)"; }
new=$(docker image inspect -f '{{.Id}}' "$image")
# The image it replaces, if nothing else uses it: its layers stay as long as the new one shares them.
[ -z "$old" ] || [ "$old" = "$new" ] || docker image rm "$old" >/dev/null 2>&1 || true
say "built $image"

cg_weigh $((1024 * containers))
[ ${#realtime[@]} -gt 0 ] || say "no real-time budget for the containers: their loops run at normal priority"

# run_stack NAME CHECK_FLAGS... -- COMPOSE_FILES...: up, check from the host, logs on failure, down
run_stack() {
  local name=$1; shift
  local check=() files
  while [ "$1" != "--" ]; do check+=("$1"); shift; done
  shift
  files="-p $project-$name $* ${router_override[*]} ${realtime[*]}"
  up_files+=("$files")
  # shellcheck disable=SC2086
  docker-compose $files up -d --no-build >"$out/$name-up.log" 2>&1 \
    || { cat "$out/$name-up.log" >&2; fail "docker-compose up"; }
  say "$name stack up; watching it from the host"
  if ! $PY -m teleop.compose_check --timeout 300 -- "${check[@]}"; then
    # shellcheck disable=SC2086
    docker-compose $files logs --no-color >"$out/$name.log" 2>&1 || true
    tail -n 60 "$out/$name.log" >&2
    fail "the $name stack is not healthy (above; every container's log: $out/$name.log)"
  fi
  if [ "$name" = secure ]; then # the same, without -c FILE (the credentials): the router must refuse it
    $PY -m teleop.compose_check --refused -- -m client --no-multicast-scouting "${check[@]:2}" \
      || fail "the secure router let a client without credentials in"
  fi
  # shellcheck disable=SC2086
  docker-compose $files down -t 5 >/dev/null 2>&1 || fail "docker-compose down"
  up_files=("${up_files[@]:0:${#up_files[@]}-1}")
  say "$name stack down"
}

begin "open stack"
run_stack open -c deploy/zenoh/open/client.json5 -e "tcp/127.0.0.1:$TELEOP_ROUTER_PORT" -- -f docker-compose.yml

begin "secure stack"
# The secure stack with throw-away secrets (never the user's out/zenoh): passwords and a test CA.
secrets=$(realpath "$out")/secrets
rm -rf "$secrets"
$PY -m deploy.zenoh.make_credentials --tls --out "$secrets" >/dev/null || fail "make_credentials"
sh deploy/zenoh/make_test_certs.sh "$secrets/certs" router localhost >/dev/null || fail "make_test_certs.sh"
export TELEOP_SECRETS=$secrets
run_stack secure -c "$secrets/operator.json5" -e "tls/127.0.0.1:$TELEOP_ROUTER_PORT" \
  --cfg "transport/link/tls/root_ca_certificate:\"$secrets/certs/ca.pem\"" -- -f deploy/compose.secure.yml
