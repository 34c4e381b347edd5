#!/usr/bin/env python3
"""Lists the functions in crates/*/src longer than a limit (default 100 lines), tests aside.

A function's length runs from its `fn` line to the line of its closing brace. Test code is left
out: files named `tests.rs` or `*_tests.rs`, files under a `tests/` folder, and `#[cfg(test)]`
modules. Exits 1 when a function is over the limit, so that scripts/check-layers.sh can enforce it.

    python3 scripts/function_lengths.py [--limit N] [--all]
"""
import argparse
import pathlib
import re
import sys

FN = re.compile(r"\bfn\s+([A-Za-z_][A-Za-z0-9_]*)")


def code_only(text):
    """The text with comments, string and character literals blanked (newlines kept)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            out.append(" " * (j - i))
            i = j
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif re.match(r'b?r#*"', text[i:i + 10]) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            m = re.match(r'b?r(#*)"', text[i:])
            end = '"' + m.group(1)
            j = text.find(end, i + m.end())
            j = n if j < 0 else j + len(end)
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            j += 1
            out.append(re.sub(r"[^\n]", " ", text[i:j]))
            i = j
        elif c == "'":
            m = re.match(r"'(\\.[^']*|[^\\'])'", text[i:])
            if m:
                out.append(" " * m.end())
                i += m.end()
            else:  # a lifetime
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def test_module_spans(code):
    """Line ranges of `#[cfg(test)] mod … { … }` blocks."""
    spans = []
    for m in re.finditer(r"#\[cfg\(test\)\]\s*(pub(\([a-z]+\))?\s+)?mod\s+\w+\s*\{", code):
        start = m.end() - 1
        end = matching_brace(code, start)
        spans.append((code.count("\n", 0, m.start()), code.count("\n", 0, end)))
    return spans


def matching_brace(code, open_at):
    depth = 0
    for j in range(open_at, len(code)):
        if code[j] == "{":
            depth += 1
        elif code[j] == "}":
            depth -= 1
            if depth == 0:
                return j
    return len(code) - 1


def functions(path):
    code = code_only(path.read_text())
    tests = test_module_spans(code)
    for m in FN.finditer(code):
        line = code.count("\n", 0, m.start())
        if any(a <= line <= b for a, b in tests):
            continue
        # the body's brace: the first `{` or `;` at depth 0 of (), <>, [] after the name
        depth, j = 0, m.end()
        while j < len(code):
            ch = code[j]
            if ch in "([":
                depth += 1
            elif ch in ")]":
                depth -= 1
            elif depth == 0 and ch in "{;":
                break
            j += 1
        if j >= len(code) or code[j] == ";":
            continue  # a declaration without a body
        end = matching_brace(code, j)
        yield m.group(1), line + 1, code.count("\n", 0, end) - line + 1


def is_test_file(path):
    return path.name == "tests.rs" or path.name.endswith("_tests.rs") or "tests" in path.parts


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limit", type=int, default=100)
    ap.add_argument("--all", action="store_true", help="list every function over 60 lines")
    args = ap.parse_args()
    root = pathlib.Path(__file__).resolve().parent.parent
    show = 60 if args.all else args.limit
    over = []
    for path in sorted(root.glob("crates/*/src/**/*.rs")):
        rel = path.relative_to(root)
        if is_test_file(rel.relative_to(*rel.parts[:3])):
            continue
        for name, line, length in functions(path):
            if length > show:
                over.append((length, f"{rel}:{line}", name))
    for length, where, name in sorted(over, reverse=True):
        print(f"{length:5d}  {where}  {name}")
    bad = [o for o in over if o[0] > args.limit]
    if bad:
        print(f"{len(bad)} function(s) over {args.limit} lines", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
