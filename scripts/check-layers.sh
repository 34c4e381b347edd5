#!/usr/bin/env bash
# The crate graph's rules (docs/architecture.md), checked on the resolved dependency tree:
# - the bus (kmpc_bus) depends on iceoryx2, serde and thiserror only, and on nothing of the
#   controller, the log or the command line (no clarabel, plotters or mcap anywhere below it);
# - the daemon (kmpcd) has no command-line parser and no plotting;
# - the command line (kmpc) is the only crate of the workspace that depends on clap or plotters.
# - the ROS 2 bridge (kmpc-ros2, crates/ros2) is the only crate of the workspace with ros2-client
#   (or its DDS, rustdds) anywhere below it.
# - the CDR messages (ros2_cdr, crates/ros2_cdr) depend on nothing: the daemon's log and the
#   rosbag import share them without taking any ROS 2 or DDS crate in.
# - inside each crate, the top-level modules (the `mod`s of lib.rs or main.rs) use each other
#   without a cycle: an edge A -> B is a `crate::B…` or `super::B…` path in A's files (a name
#   the crate root re-exports from B counts as B), comments and `#[cfg(test)]` code aside.
# - in kmpc, no subcommand's module uses another subcommand's module.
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
cdr_direct=$(direct ros2_cdr | tr '\n' ' ')
if [ -n "$cdr_direct" ]; then
  echo "ros2_cdr must depend on nothing; it depends on: $cdr_direct"
  fail=1
fi
for member in $members; do
  [ "$member" = kmpc-ros2 ] && continue
  for crate in ros2-client rustdds; do
    if below "$member" | grep -qx "$crate"; then echo "$member depends on $crate (only kmpc-ros2 may)"; fail=1; fi
  done
done
# the module graph of each crate: reads `cargo metadata --no-deps` on stdin, prints each cycle
module_cycles=$(cat <<'PY'
import json, os, re, subprocess, sys

def strip_comments(text):
    # line comments (doc comments too) and block comments; string literals are left alone,
    # which at worst adds an edge a string names
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    return re.sub(r"//[^\n]*", "", text)

def drop_test_modules(text):
    # inline `#[cfg(test)] mod name { ... }`: test code may use anything
    out, i = [], 0
    for m in re.finditer(r"#\[cfg\(test\)\]\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+\w+\s*\{", text):
        if m.start() < i:
            continue
        out.append(text[i:m.start()])
        depth, j = 1, m.end()
        while j < len(text) and depth:
            depth += {"{": 1, "}": -1}.get(text[j], 0)
            j += 1
        i = j
    out.append(text[i:])
    return "".join(out)

def top_level_modules(root_text):
    # `mod name;` of the crate root, except `#[cfg(test)]` ones: name -> declared path or None
    mods = {}
    for m in re.finditer(r"((?:#\[[^\]]*\]\s*)*)(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*;", root_text):
        attrs, name = m.group(1), m.group(2)
        if "cfg(test)" in attrs:
            continue
        path = re.search(r'#\[path\s*=\s*"([^"]+)"\]', attrs)
        mods[name] = path.group(1) if path else None
    return mods

def module_files(src, name, path):
    # the files of a top-level module: name.rs or name/mod.rs, everything under name/, and the
    # files its own `#[path]` attributes name (non-test ones)
    files = []
    main = os.path.join(src, path) if path else None
    for cand in ([main] if main else []) + [os.path.join(src, name + ".rs"), os.path.join(src, name, "mod.rs")]:
        if cand and os.path.isfile(cand):
            files.append(cand)
            break
    d = os.path.join(src, name)
    if os.path.isdir(d):
        for dp, _, fs in os.walk(d):
            files += [os.path.join(dp, f) for f in sorted(fs) if f.endswith(".rs")]
    return sorted(set(files))

def split_items(body):
    items, depth, cur = [], 0, ""
    for ch in body:
        if ch in "{": depth += 1
        if ch in "}": depth -= 1
        if ch == "," and depth == 0:
            items.append(cur); cur = ""
        else:
            cur += ch
    items.append(cur)
    return [i.strip() for i in items if i.strip()]

def root_names(text, pos):
    # the names after `crate::` at `pos`: one identifier, or the items of a `{…}` group
    rest = text[pos:]
    if rest.startswith("{"):
        depth, j = 0, 0
        for j, ch in enumerate(rest):
            depth += {"{": 1, "}": -1}.get(ch, 0)
            if depth == 0:
                break
        return [re.match(r"\w*", it).group(0) for it in split_items(rest[1:j])]
    m = re.match(r"\w+", rest)
    return [m.group(0)] if m else []

def reexports(root_text):
    # `pub use module::{A, B as C, d::E};` at the crate root: name -> module
    names = {}
    for m in re.finditer(r"pub\s+use\s+(?:crate::|self::)?(\w+)::", root_text):
        module = m.group(1)
        body_start = m.end()
        rest = root_text[body_start:]
        if rest.startswith("{"):
            depth = 0
            for j, ch in enumerate(rest):
                depth += {"{": 1, "}": -1}.get(ch, 0)
                if depth == 0:
                    break
            items = split_items(rest[1:j])
        else:
            items = [re.match(r"[\w:]+(?:\s+as\s+\w+)?", rest).group(0)]
        for it in items:
            alias = re.search(r"\bas\s+(\w+)\s*$", it)
            name = alias.group(1) if alias else re.split(r"::", it)[-1].strip()
            if re.fullmatch(r"\w+", name):
                names[name] = module
    return names

def edges(src, root):
    root_text = strip_comments(open(os.path.join(src, root)).read())
    mods = top_level_modules(root_text)
    exported = reexports(root_text)
    def resolve(name):
        return name if name in mods else exported.get(name)
    graph = {m: set() for m in mods}
    for m, path in mods.items():
        for f in module_files(src, m, path):
            rel = os.path.relpath(f, src)
            parts = rel[:-3].split(os.sep)
            if parts[-1] == "mod":
                parts = parts[:-1]
            depth = len(parts)  # `super::` from a file `depth` deep reaches the root at `depth` supers
            text = drop_test_modules(strip_comments(open(f).read()))
            for r in re.finditer(r"\bcrate::", text):
                for n in root_names(text, r.end()):
                    t = resolve(n)
                    if t and t != m:
                        graph[m].add(t)
            for r in re.finditer(r"\b((?:super::)+)", text):
                if r.group(1).count("super::") != depth:
                    continue
                for n in root_names(text, r.end()):
                    t = resolve(n)
                    if t and t != m:
                        graph[m].add(t)
    return graph

def cycles(graph):
    # Tarjan's strongly connected components; each one with more than one module is a cycle
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    def visit(v):
        index[v] = low[v] = counter[0]; counter[0] += 1
        stack.append(v); on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w); low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop(); on.discard(w); comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))
    sys.setrecursionlimit(10000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out

def one_cycle(graph, comp):
    # a shortest path back to the first module, for the message
    start, comp = comp[0], set(comp)
    prev, queue = {start: None}, [start]
    for v in queue:
        for w in sorted(graph[v]):
            if w == start:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return list(reversed(path)) + [start]
            if w in comp and w not in prev:
                prev[w] = v; queue.append(w)
    return sorted(comp)

meta = json.loads(sys.stdin.read())
found = 0
for pkg in meta["packages"]:
    src = os.path.join(os.path.dirname(pkg["manifest_path"]), "src")
    for root in ("lib.rs", "main.rs"):
        if not os.path.isfile(os.path.join(src, root)):
            continue
        graph = edges(src, root)
        for comp in cycles(graph):
            found += 1
            print(f"module cycle in {pkg['name']} ({root}): " + " -> ".join(one_cycle(graph, comp)))
        if pkg["name"] == "kmpc":
            # the subcommands (`Variant(module::…Args)` in the root) share code through modules
            # of their own, never through each other
            root_text = strip_comments(open(os.path.join(src, root)).read())
            subcommands = set(re.findall(r"\(\s*(\w+)::\w+Args\s*\)", root_text))
            for m in sorted(subcommands):
                for other in sorted(graph.get(m, set()) & subcommands):
                    found += 1
                    print(f"subcommand {m} uses subcommand {other} in kmpc ({root}): move what they share into a module of its own")
sys.exit(1 if found else 0)
PY
)
if ! cargo metadata --no-deps --format-version 1 | python3 -c "$module_cycles"; then
  fail=1
fi
# no function in crates/*/src longer than 100 lines (tests aside): a longer one is asking to be split
if ! python3 "$(dirname "$0")/function_lengths.py" --limit 100; then
  fail=1
fi
[ "$fail" = 0 ] && echo "layers: kmpc_bus ($bus_direct) <- kmpcd <- kmpc; clap and plotters in kmpc only; ros2-client in kmpc-ros2 only; ros2_cdr on nothing; no module cycle; no kmpc subcommand using another; no function over 100 lines"
exit "$fail"
