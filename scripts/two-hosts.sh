#!/usr/bin/env bash
# Two (or three) "hosts" on one machine, for trying and testing armrt across hosts: each host is a network
# namespace with its own mount namespace, whose /dev/shm and /tmp/iceoryx2 are fresh tmpfs mounts, so nothing
# passes between hosts through shared memory; the hosts are joined by veth pairs to host a (10.<N>.<K>.1 on a,
# 10.<N>.<K>.2 on the other). Each host after a also has its own time namespace whose CLOCK_MONOTONIC (and
# CLOCK_BOOTTIME) runs K·1000 s ahead of a's, as two machines' clocks are unrelated: a figure that subtracts
# one host's stamp from another's shows it. ARMRT_SAME_CLOCK=1 leaves every host on one clock (the benchmark
# uses it to split the round trip into its two legs). Needs root.
#
#   scripts/two-hosts.sh up NAME [HOSTS]      create hosts a b (HOSTS: "a b c") for NAME, print their addresses
#   scripts/two-hosts.sh exec NAME HOST CMD…  run CMD on HOST (its network, its /dev/shm)
#   scripts/two-hosts.sh down NAME            remove them
set -euo pipefail

state=/run/armrt-hosts
cmd=${1:-}
name=${2:-}
[ -n "$cmd" ] && [ -n "$name" ] || { sed -n '2,9p' "$0" >&2; exit 2; }
[[ $name =~ ^[A-Za-z0-9_-]{1,24}$ ]] || { echo "two-hosts.sh: NAME must be 1-24 of A-Z a-z 0-9 _ -" >&2; exit 2; }
# A stable /16 per name (10.100-227.x.x) keeps parallel sets of hosts apart.
net=$((100 + $(printf '%s' "$name" | cksum | cut -d' ' -f1) % 128))
ns() { echo "armrt-$name-$1"; }

private_state_dir() {
  mkdir -p "$state"
  # Mount namespaces are kept alive by a bind mount on a file, which needs a private mount below it.
  if ! mountpoint -q "$state"; then
    mount --bind "$state" "$state"
    mount --make-private "$state"
  fi
}

case "$cmd" in
  up)
    hosts=${3:-a b}
    private_state_dir
    k=0
    for host in $hosts; do
      ip netns add "$(ns "$host")"
      ip -n "$(ns "$host")" link set lo up
      touch "$state/$name-$host.mnt"
      # The host's own /dev/shm and iceoryx2 folder, private to its mount namespace.
      unshare --mount="$state/$name-$host.mnt" --propagation private \
        sh -c 'mount -t tmpfs -o size=512m tmpfs /dev/shm && mkdir -p /tmp/iceoryx2 && mount -t tmpfs tmpfs /tmp/iceoryx2'
      if [ "$host" != a ]; then
        k=$((k + 1))
        if [ "${ARMRT_SAME_CLOCK:-0}" != 1 ]; then
          touch "$state/$name-$host.time"
          unshare --time="$state/$name-$host.time" --monotonic $((k * 1000)) --boottime $((k * 1000)) true
        fi
        ip link add "va$k-$name" type veth peer name "vb$k-$name"
        ip link set "va$k-$name" netns "$(ns a)"
        ip link set "vb$k-$name" netns "$(ns "$host")"
        ip -n "$(ns a)" addr add "10.$net.$k.1/24" dev "va$k-$name"
        ip -n "$(ns "$host")" addr add "10.$net.$k.2/24" dev "vb$k-$name"
        ip -n "$(ns a)" link set "va$k-$name" up
        ip -n "$(ns "$host")" link set "vb$k-$name" up
        echo "$host 10.$net.$k.2 (a: 10.$net.$k.1)"
      fi
    done
    ;;
  exec)
    host=${3:?host}
    shift 3
    clock=()
    [ -e "$state/$name-$host.time" ] && clock=(--time="$state/$name-$host.time")
    exec nsenter --net="/run/netns/$(ns "$host")" --mount="$state/$name-$host.mnt" ${clock[@]+"${clock[@]}"} --wd="$PWD" -- "$@"
    ;;
  down)
    for netns in $(ip netns list | awk '{print $1}' | grep "^armrt-$name-" || true); do
      host=${netns#armrt-$name-}
      # Whatever still runs on that host goes with it.
      for pid in $(ip netns pids "$netns" 2>/dev/null); do kill -9 "$pid" 2>/dev/null || true; done
      umount "$state/$name-$host.mnt" 2>/dev/null || true
      rm -f "$state/$name-$host.mnt"
      umount "$state/$name-$host.time" 2>/dev/null || true
      rm -f "$state/$name-$host.time"
      ip netns del "$netns"
    done
    ;;
  *) sed -n '2,9p' "$0" >&2; exit 2 ;;
esac
