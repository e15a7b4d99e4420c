#!/usr/bin/env python3
"""Import cycles between the modules of Rust crates: no module may import a module that
imports it, directly or through others.

    python3 tests/tools/modcycles.py CRATE_SRC_DIR [CRATE_SRC_DIR ...]
    python3 tests/tools/modcycles.py --workspace     # every crate of this workspace

A module is a file (`a.rs`, `a/mod.rs`) or an inline `mod name { ... }`. Module M uses N
when M's code (comments and strings left out) names a path `crate::N...`, `super::...`,
`self::...`, or starts a path with one of M's child modules; the path is resolved to the
longest module it reaches. `mod` declarations and re-exports (`pub use`, `pub(crate) use`)
are not uses: they declare the tree and its API. A test module is a module like any other. Prints every
cycle (each strongly connected component of more than one module) and exits 1 if there is
one.
"""
import os
import re
import sys


def strip(src):
    """Removes comments, string and char literals (keeps newlines)."""
    out, i, n = [], 0, len(src)
    while i < n:
        c = src[i]
        if src.startswith("//", i):
            j = src.find("\n", i)
            i = n if j < 0 else j
        elif src.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if src.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif src.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    i += 1
        elif c == "r" and re.match(r'r#*"', src[i:i + 10]) and not (i and (src[i - 1].isalnum() or src[i - 1] == "_")):
            m = re.match(r'r(#*)"', src[i:])
            end = src.find('"' + m.group(1), i + len(m.group(0)))
            i = n if end < 0 else end + 1 + len(m.group(1))
            out.append('""')
        elif c == '"':
            i += 1
            while i < n and src[i] != '"':
                i += 2 if src[i] == "\\" else 1
            i += 1
            out.append('""')
        elif c == "'" and re.match(r"'(\\.|[^\\'])'", src[i:i + 4] if src[i + 1:i + 2] != "\\" else src[i:i + 12]):
            m = re.match(r"'(\\u\{[0-9a-fA-F]+\}|\\.|[^\\'])'", src[i:])
            if m:
                i += len(m.group(0))
                out.append("' '")
            else:
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return "".join(out)


class Module:
    def __init__(self, path, file):
        self.path = path  # tuple of names, () for the crate root
        self.file = file
        self.children = {}
        self.code = ""
        self.is_test = False


def parse_crate(src_dir):
    root_file = os.path.join(src_dir, "lib.rs")
    if not os.path.exists(root_file):
        root_file = os.path.join(src_dir, "main.rs")
    mods = {}

    def load(path, file, code=None, is_test=False):
        m = Module(path, file)
        m.is_test = is_test
        mods[path] = m
        text = strip(open(file, encoding="utf-8").read()) if code is None else code
        base = os.path.dirname(file)
        stem = os.path.splitext(os.path.basename(file))[0]
        child_dir = base if (code is None and (stem in ("lib", "main", "mod") or path == ())) else os.path.join(base, stem) if code is None else None
        body = []
        i = 0
        decl = re.compile(r"(#\[cfg\(test\)\]\s*)?(?:pub(?:\([^)]*\))?\s+)?mod\s+([A-Za-z_][A-Za-z0-9_]*)\s*([;{])")
        while True:
            mt = decl.search(text, i)
            if not mt:
                body.append(text[i:])
                break
            body.append(text[i:mt.start()])
            name, kind = mt.group(2), mt.group(3)
            test = bool(mt.group(1)) or name == "tests" or is_test
            if kind == ";":
                d = child_dir if child_dir is not None else base
                for cand in (os.path.join(d, name + ".rs"), os.path.join(d, name, "mod.rs")):
                    if os.path.exists(cand):
                        m.children[name] = load(path + (name,), cand, is_test=test)
                        break
                i = mt.end()
            else:
                depth, j = 1, mt.end()
                while j < len(text) and depth:
                    depth += {"{": 1, "}": -1}.get(text[j], 0)
                    j += 1
                inner = Module(path + (name,), file)
                m.children[name] = inner
                sub = load_inline(path + (name,), file, text[mt.end():j - 1], test, child_dir, name)
                m.children[name] = sub
                i = j
        m.code = "".join(body)
        return m

    def load_inline(path, file, code, is_test, parent_dir, name):
        # an inline module's file children would live in parent_dir/name/
        m = Module(path, file)
        m.is_test = is_test
        mods[path] = m
        m.code = code
        return m

    load((), root_file)
    return mods


PATH = re.compile(r"(?<![A-Za-z0-9_:])((?:crate|super|self|[A-Za-z_][A-Za-z0-9_]*)(?:\s*::\s*[A-Za-z_][A-Za-z0-9_]*)+)")
GROUP = re.compile(r"(?<!pub )(?<!\) )\buse\s+([^;]+);")
REEXPORT = re.compile(r"\bpub(?:\([^)]*\))?\s+use\s+[^;]+;")


def expand_use(tree):
    """`a::{b, c::{d}}` -> ['a::b', 'a::c::d']"""
    tree = re.sub(r"\s+", "", tree)
    out = []

    def rec(prefix, t):
        parts, depth, cur = [], 0, ""
        for ch in t:
            if ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
            if ch == "," and depth == 0:
                parts.append(cur)
                cur = ""
            else:
                cur += ch
        if cur:
            parts.append(cur)
        for p in parts:
            k = p.find("::{")
            if k >= 0 and p.endswith("}"):
                rec(prefix + p[:k] + "::", p[k + 3:-1])
            elif p.startswith("{") and p.endswith("}"):
                rec(prefix, p[1:-1])
            else:
                out.append(prefix + p.split(" as ")[0])

    rec("", tree)
    return out


def edges_of(mods):
    edges = {p: set() for p in mods}
    for path, m in mods.items():
        refs = []
        code = REEXPORT.sub(" ", m.code)
        for u in GROUP.finditer(code):
            refs += expand_use(u.group(1))
        refs += [re.sub(r"\s+", "", r) for r in PATH.findall(code)]
        for r in refs:
            segs = [s for s in r.split("::") if s]
            if not segs:
                continue
            if segs[0] == "crate":
                base, rest = (), segs[1:]
            elif segs[0] == "self":
                base, rest = path, segs[1:]
            elif segs[0] == "super":
                base, k = path, 0
                while k < len(segs) and segs[k] == "super":
                    base, k = base[:-1], k + 1
                rest = segs[k:]
            elif segs[0] in m.children:
                base, rest = path, segs
            else:
                continue
            if base is None:
                continue
            target = base
            for s in rest:
                if target + (s,) in mods:
                    target = target + (s,)
                else:
                    break
            if target == path or target == ():
                continue
            # a parent naming its own descendants is the tree, not a use, unless the child
            # names it back (that is the cycle we look for); keep the edge
            src = path
            if target != src and not (len(target) > len(src) and target[:len(src)] == src and src == ()):
                edges[src].add(target)
    return edges


def sccs(edges):
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]
    sys.setrecursionlimit(10000)

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges.get(v, ()):
            if w not in index:
                visit(w)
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
                out.append(comp)

    for v in list(edges):
        if v not in index:
            visit(v)
    return out


def name(p):
    return "::".join(("crate",) + p)


def workspace_src_dirs(root):
    dirs = []
    for dp, dn, fn in os.walk(root):
        dn[:] = [d for d in dn if d not in ("target", ".git", "node_modules")]
        if "Cargo.toml" in fn and os.path.isdir(os.path.join(dp, "src")):
            dirs.append(os.path.join(dp, "src"))
    return sorted(dirs)


def main(argv):
    if argv[1:] == ["--workspace"]:
        dirs = workspace_src_dirs(os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", ".."))
    else:
        dirs = argv[1:]
    if not dirs:
        print(__doc__)
        return 2
    bad = 0
    for d in dirs:
        mods = parse_crate(d)
        edges = edges_of(mods)
        n_edges = sum(len(v) for v in edges.values())
        cyc = sccs(edges)
        rel = os.path.relpath(d)
        if cyc:
            bad += len(cyc)
            for c in cyc:
                print(f"{rel}: cycle: " + " <-> ".join(sorted(name(p) for p in c)))
                for p in sorted(c):
                    inside = sorted(name(t) for t in edges[p] if t in c)
                    print(f"    {name(p)} uses {', '.join(inside)}")
        else:
            print(f"{rel}: {len(mods)} modules, {n_edges} uses, no cycle")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
