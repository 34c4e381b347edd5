#!/usr/bin/env bash
# The crate graph's rules (docs/architecture.md), checked on the resolved dependency tree:
# - the bus (kmpc_bus) depends on iceoryx2, serde and thiserror only, and on nothing of the
#   controller, the log or the command line (no clarabel, plotters or mcap anywhere below it);
# - the daemon (kmpcd) has no command-line parser and no plotting;
# - the command line (kmpc) is the only crate of the workspace that depends on clap or plotters.
# (Cycles between crates are refused by cargo itself.) Exits non-zero on a broken rule.
set -euo pipefail
cd "$(dirname "$0")/.."

fail=0
below() { cargo tree -p "$1" -e normal --prefix none | sed 's/ (\*)$//' | awk '{print $1}' | sort -u; }
direct() { cargo tree -p "$1" -e normal --prefix none --depth 1 | tail -n +2 | awk '{print $1}' | sort -u; }

bus_direct=$(direct kmpc_bus | tr '\n' ' ')
if [ "$bus_direct" != "iceoryx2 serde thiserror " ]; then
  echo "kmpc_bus must depend on iceoryx2, serde and thiserror only; it depends on: $bus_direct"
  fail=1
fi
for crate in clarabel plotters mcap clap sim koopman apst_mpc kmpcd; do
  if below kmpc_bus | grep -qx "$crate"; then echo "kmpc_bus depends on $crate"; fail=1; fi
done
for crate in clap plotters indicatif kmpc; do
  if below kmpcd | grep -qx "$crate"; then echo "kmpcd depends on $crate"; fail=1; fi
done
members=$(cargo metadata --no-deps --format-version 1 |
  python3 -c 'import json,sys; print(" ".join(p["name"] for p in json.load(sys.stdin)["packages"]))')
for member in $members; do
  [ "$member" = kmpc ] && continue
  for crate in clap plotters; do
    if direct "$member" | grep -qx "$crate"; then echo "$member depends on $crate (only kmpc may)"; fail=1; fi
  done
done
[ "$fail" = 0 ] && echo "layers: kmpc_bus ($bus_direct) <- kmpcd <- kmpc; clap and plotters in kmpc only"
exit "$fail"
