#!/usr/bin/env python3
# Usage: python3 planner/scripts/module_cycles.py planner/src  (prints each module's edges, then "cycles: none" or the strongly connected components)
"""List module dependency edges (crate::X / super::X in code, not comments) in a crate's src and report cycles."""
import os, re, sys
root = sys.argv[1]
mods = {}
for d, _, fs in os.walk(root):
    for f in fs:
        if not f.endswith('.rs'): continue
        p = os.path.join(d, f)
        rel = os.path.relpath(p, root)[:-3]
        parts = rel.split('/')
        if parts[-1] == 'mod': parts = parts[:-1]
        name = '::'.join(parts)
        if name == 'lib': name = ''
        mods[name] = p
def resolve(path):
    # longest known module prefix
    parts = path.split('::')
    for i in range(len(parts), 0, -1):
        cand = '::'.join(parts[:i])
        if cand in mods: return cand
    return None
edges = {}
for name, p in mods.items():
    src = open(p).read()
    # strip #[cfg(test)] mod tests blocks roughly: ignore lines after '#[cfg(test)]' at top level
    lines = []
    for line in src.split('\n'):
        if line.strip().startswith('#[cfg(test)]'): break
        s = line.strip()
        if s.startswith('//'): continue
        lines.append(line)
    code = '\n'.join(lines)
    out = set()
    # expand `use crate::{a, b::c}` groups
    for m in re.finditer(r'crate::\{([^}]*)\}', code):
        for it in m.group(1).split(','):
            it = it.strip().split('::')[0].strip()
            if it and it[0].islower():
                r = resolve(it)
                if r is not None: out.add(r)
    for m in re.finditer(r'crate::((?:[a-z_][a-z0-9_]*)(?:::[a-z_][a-z0-9_]*)*)', code):
        r = resolve(m.group(1))
        if r is not None: out.add(r)
    parent = name.rsplit('::', 1)[0] if '::' in name else ''
    for m in re.finditer(r'\bsuper::((?:[a-z_][a-z0-9_]*)(?:::[a-z_][a-z0-9_]*)*)', code):
        full = (parent + '::' if parent else '') + m.group(1)
        r = resolve(full)
        if r is not None: out.add(r)
    out.discard(name)
    # a module using its own children is not an edge of interest for cycles between siblings, keep it anyway
    edges[name] = sorted(out)
for n in sorted(edges):
    if n: print(f'{n or "lib"} -> {", ".join(edges[n])}')
# cycles via Tarjan SCC (ignore lib root, which re-exports everything)
idx = {}; low = {}; st = []; on = set(); sccs = []; c = [0]
def sc(v):
    idx[v] = low[v] = c[0]; c[0] += 1; st.append(v); on.add(v)
    for w in edges.get(v, []):
        if w == '': continue
        if w not in idx: sc(w); low[v] = min(low[v], low[w])
        elif w in on: low[v] = min(low[v], idx[w])
    if low[v] == idx[v]:
        comp = []
        while True:
            w = st.pop(); on.discard(w); comp.append(w)
            if w == v: break
        if len(comp) > 1: sccs.append(comp)
for v in edges:
    if v and v not in idx: sc(v)
print('cycles:', sccs if sccs else 'none')
