"""The project's structure in numbers: import cycles among modules, and the largest modules.

An import cycle is a set of two or more modules of ``certify``, ``planners`` and
``verifiers`` that reach each other through imports (a strongly connected
component of the module import graph, lazy imports inside functions included,
as grimp, import-linter's graph builder, sees them). The layering contract
itself is checked by ``lint-imports`` (``[tool.importlinter]`` in pyproject.toml);
this script counts what that contract cannot name: cycles anywhere.

    python -m benchmarks.structure [--top 10]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import grimp
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

PACKAGES = ("certify", "planners", "verifiers")


def import_cycles(packages: tuple[str, ...] = PACKAGES) -> list[list[str]]:
    """Every import cycle (strongly connected set of >= 2 modules), largest first."""
    graph = grimp.build_graph(*packages, include_external_packages=False)
    modules = sorted(graph.modules)
    pos = {m: k for k, m in enumerate(modules)}
    edges = [(pos[a], pos[b]) for a in modules for b in graph.find_modules_directly_imported_by(a) if b in pos]
    rows, cols = (np.array(x, dtype=np.int64) for x in zip(*edges, strict=True)) if edges else ([], [])
    adj = csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(modules), len(modules)))
    _, label = connected_components(adj, directed=True, connection="strong")
    groups: dict[int, list[str]] = {}
    for m, lab in zip(modules, label, strict=True):
        groups.setdefault(int(lab), []).append(m)
    return sorted((g for g in groups.values() if len(g) > 1), key=len, reverse=True)


def largest_modules(top: int, packages: tuple[str, ...] = PACKAGES) -> list[tuple[int, str]]:
    """(lines, path) of the ``top`` longest Python files of the packages."""
    root = Path(__file__).resolve().parent.parent
    sizes = [(len(p.read_text().splitlines()), str(p.relative_to(root)))
             for pkg in packages for p in (root / pkg).rglob("*.py")]
    return sorted(sizes, reverse=True)[:top]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=10, help="how many of the largest modules to list")
    args = ap.parse_args()
    cycles = import_cycles()
    print(f"import cycles among modules of {', '.join(PACKAGES)}: {len(cycles)}")
    for c in cycles:
        print("  " + " <-> ".join(c))
    print(f"largest {args.top} modules (lines):")
    for n, path in largest_modules(args.top):
        print(f"  {n:5d}  {path}")


if __name__ == "__main__":
    main()
