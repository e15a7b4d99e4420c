#!/usr/bin/env python3
"""Import cycles between the modules of one Rust crate.

Usage: modcycles.py [--depth N] [--edges] CRATE/src

Reads every .rs file under the given src/ directory, takes each file as a module
(lib.rs/main.rs the crate root, foo.rs and foo/mod.rs `crate::foo`, foo/bar.rs
`crate::foo::bar`; inline `mod x { ... }` blocks count as part of their file) and lists
the edges "module A names module B": `use` declarations (also `pub use` re-exports) and
paths in code starting with `crate::`, `super::`, `self::` or a child module's name.
Comments and string literals are skipped; a `mod x;` declaration is not an edge.
A path resolves to the longest prefix that is a module of the crate, so
`use crate::a::b::C` is an edge to `crate::a::b` when that is a file, else to `crate::a`.

With --depth N every module is collapsed to its first N path segments below the crate
(--depth 1: top-level modules only) before looking for cycles. --edges prints the edges.

Prints every cycle (each strongly connected component with more than one module, and
one loop through it) and exits 1 when there is any, 0 when there is none.
"""

import argparse
import os
import re
import sys


def strip_comments_and_strings(text):
    """The text with comments, string and char literals blanked out (newlines kept)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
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
            out.append("\n" * text.count("\n", i, j))
            i = j
        elif c == "r" and re.match(r'r#*"', text[i:i + 300]) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            m = re.match(r'r(#*)"', text[i:])
            end = '"' + m.group(1)
            j = text.find(end, i + len(m.group(0)))
            j = n if j < 0 else j + len(end)
            out.append(" " + "\n" * text.count("\n", i, j))
            i = j
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append(" " + "\n" * text.count("\n", i, j))
            i = j + 1
        elif c == "'":
            # A char literal ('a', '\n', '\u{1F600}') or a lifetime ('a): blank only the former.
            m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\.|[^\\'])'", text[i:])
            if m:
                out.append(" ")
                i += len(m.group(0))
            else:
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


def module_of(src, path):
    """Module path (tuple of segments below the crate) of a file."""
    rel = os.path.relpath(path, src)
    parts = rel[:-3].split(os.sep)
    if parts in (["lib"], ["main"]):
        return ()
    if parts[-1] == "mod":
        parts = parts[:-1]
    return tuple(parts)


def expand_use_tree(tree):
    """`a::{b, c::{d, e}}` → [a::b, a::c::d, a::c::e] (as segment lists)."""
    tree = re.sub(r"\s+", "", tree)
    results = []

    def rec(prefix, s):
        # split s at top-level commas
        items, depth, cur = [], 0, ""
        for ch in s:
            if ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
            if ch == "," and depth == 0:
                items.append(cur)
                cur = ""
            else:
                cur += ch
        if cur:
            items.append(cur)
        for item in items:
            if not item:
                continue
            brace = item.find("{")
            if brace >= 0:
                head = item[:brace].rstrip(":")
                inner = item[brace + 1:item.rfind("}")]
                segs = [x for x in head.split("::") if x]
                rec(prefix + segs, inner)
            else:
                # (`as` aliases were removed by the caller, before the spaces)
                results.append(prefix + [x for x in item.split("::") if x])

    rec([], tree)
    return results


USE_RE = re.compile(r"\buse\s+((?:::)?[A-Za-z_][\w:]*(?:\s*::\s*)?(?:\{[^;]*\})?|\{[^;]*\})\s*;", re.S)
PATH_RE = re.compile(r"(?<![\w:])((?:crate|super|self)(?:\s*::\s*[A-Za-z_]\w*)+)")
INLINE_MOD_RE = re.compile(r"\bmod\s+([A-Za-z_]\w*)\s*\{")


def resolve(segs, here, modules):
    """Module a path (segment list) used in module `here` names, or None (external)."""
    if not segs:
        return None
    first = segs[0]
    if first == "crate":
        base, rest = (), segs[1:]
    elif first in ("self", "super"):
        base, rest = here, segs
        while rest and rest[0] in ("self", "super"):
            if rest[0] == "super":
                base = base[:-1]
            rest = rest[1:]
    elif here + (first,) in modules:
        base, rest = here, segs
    else:
        return None
    best = base
    for k in range(1, len(rest) + 1):
        cand = base + tuple(rest[:k])
        if cand in modules:
            best = cand
        else:
            break
    return best


def scan_file(text, file_mod):
    """(module path where it occurs, path segments) for every use and qualified path."""
    code = strip_comments_and_strings(text)
    # inline module spans: positions → module path
    spans = []  # (start, end, path)
    stack = []  # (path, depth at open)
    depth = 0
    pending = {}
    for m in INLINE_MOD_RE.finditer(code):
        pending[m.end() - 1] = m.group(1)
    cur = file_mod
    for pos, ch in enumerate(code):
        if ch == "{":
            depth += 1
            if pos in pending:
                stack.append((cur, depth, pos))
                cur = cur + (pending[pos],)
        elif ch == "}":
            if stack and stack[-1][1] == depth:
                parent, _, start = stack.pop()
                spans.append((start, pos, cur))
                cur = parent
            depth -= 1

    def where(pos):
        best, size = file_mod, None
        for s, e, p in spans:
            if s <= pos <= e and (size is None or e - s < size):
                best, size = p, e - s
        return best

    found = []
    use_spans = []
    for m in USE_RE.finditer(code):
        tree = m.group(1)
        tree = re.sub(r"\s+as\s+\w+", "", tree)
        for segs in expand_use_tree(tree):
            segs = [s for s in segs if s not in ("*",)]
            found.append((where(m.start()), segs))
        use_spans.append((m.start(), m.end()))
    for m in PATH_RE.finditer(code):
        if any(s <= m.start() < e for s, e in use_spans):
            continue
        segs = [s.strip() for s in m.group(1).split("::")]
        found.append((where(m.start()), segs))
    # paths starting with a child module's name (`nn::Network` after `mod nn;`) are
    # found by resolve() from the use trees; in code they are matched here:
    for m in re.finditer(r"(?<![\w:])([a-z_]\w*)\s*::\s*([A-Za-z_]\w*)", code):
        if any(s <= m.start() < e for s, e in use_spans):
            continue
        if m.group(1) in ("crate", "super", "self"):
            continue
        found.append((where(m.start()), [m.group(1), m.group(2)]))
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("src", help="a crate's src/ directory")
    ap.add_argument("--depth", type=int, default=0, help="collapse modules to N segments")
    ap.add_argument("--edges", action="store_true", help="print the edges too")
    args = ap.parse_args()
    src = os.path.abspath(args.src)
    if not os.path.isdir(src):
        print(f"modcycles: {args.src}: not a directory", file=sys.stderr)
        return 2
    files = {}
    for root, dirs, names in os.walk(src):
        dirs.sort()
        for name in sorted(names):
            if name.endswith(".rs"):
                path = os.path.join(root, name)
                files[module_of(src, path)] = path
    modules = set(files)
    # inline modules are collapsed onto their file: make them resolvable.
    texts = {}
    for mod, path in files.items():
        with open(path, encoding="utf-8") as f:
            texts[mod] = f.read()
    inline = {}
    for mod, text in texts.items():
        code = strip_comments_and_strings(text)
        for m in INLINE_MOD_RE.finditer(code):
            inline[mod + (m.group(1),)] = mod
    all_modules = modules | set(inline)

    def file_node(mod):
        while mod not in modules and mod in inline:
            mod = inline[mod]
        while mod not in modules and mod:
            mod = mod[:-1]
        return mod

    def collapse(mod):
        return mod[: args.depth] if args.depth > 0 else mod

    edges = {}
    for mod, text in texts.items():
        for here, segs in scan_file(text, mod):
            target = resolve(segs, here, all_modules)
            if target is None:
                continue
            a, b = collapse(file_node(here)), collapse(file_node(target))
            if a == b:
                continue
            # a module naming its own ancestor through `super::` is still an edge;
            # the crate root declaring children is not (mod declarations are not scanned).
            edges.setdefault(a, set()).add(b)

    def name(mod):
        return "crate" + "".join("::" + s for s in mod)

    if args.edges:
        for a in sorted(edges):
            for b in sorted(edges[a]):
                print(f"{name(a)} -> {name(b)}")

    # Tarjan's strongly connected components.
    nodes = sorted({collapse(m) for m in modules} | set(edges))
    index, low, on, stack, sccs = {}, {}, set(), [], []
    counter = [0]
    sys.setrecursionlimit(10000)

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                strong(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                sccs.append(sorted(comp))

    for v in nodes:
        if v not in index:
            strong(v)

    def loop_through(comp):
        """One cycle inside a strongly connected component (breadth-first back to start)."""
        members = set(comp)
        start = comp[0]
        prev, queue, seen = {}, [start], {start}
        while queue:
            v = queue.pop(0)
            for w in sorted(edges.get(v, ())):
                if w not in members:
                    continue
                if w == start:
                    path = [v]
                    while path[-1] != start:
                        path.append(prev[path[-1]])
                    return list(reversed(path)) + [start]
                if w not in seen:
                    seen.add(w)
                    prev[w] = v
                    queue.append(w)
        return comp

    for comp in sccs:
        print("cycle among: " + ", ".join(name(m) for m in comp))
        print("  e.g. " + " -> ".join(name(m) for m in loop_through(comp)))
    if sccs:
        print(f"{len(sccs)} import cycle(s) in {args.src}")
        return 1
    print(f"no import cycles in {args.src} ({len(modules)} modules)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
