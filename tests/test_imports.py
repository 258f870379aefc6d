"""The import graph of the package (humanx_jax, envs, train, eval), read with ``ast``: every
``import`` statement, at module level or inside a function (a lazy import is still a
dependency), must keep the graph free of cycles, and eval/ and live/ import no command module
(``humanx_jax.react``, ``humanx_jax.cli``)."""

from __future__ import annotations

import ast
import functools
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("humanx_jax", "envs", "train", "eval")
COMMANDS = ("humanx_jax.react", "humanx_jax.cli")
# Edges in other developers' work in progress (issue 25) when this test was written, each with
# the one-line fix; remove an entry once fixed (none left).
PENDING: set[tuple[str, str]] = set()


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for f in sorted((ROOT / pkg).rglob("*.py")):
            parts = f.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = f
    return out


def _imports(name: str, path: Path, known) -> set[str]:
    """The package modules ``name`` imports (``from a import b`` counts a.b when that is a
    module, else a)."""
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.name == "__init__.py"
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parent = name.split(".")[: len(name.split(".")) - node.level + is_pkg]
                base = ".".join(parent + ([base] if base else []))
            targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in known else base
                       for a in node.names]
        else:
            continue
        for t in targets:
            while t and t not in known:       # a.b.c where only a.b is a module
                t = t.rpartition(".")[0]
            if t and t != name:
                found.add(t)
    return found


@functools.lru_cache(maxsize=1)
def import_graph() -> dict[str, set[str]]:
    """{module: the package modules it imports}, without the PENDING edges."""
    mods = _modules()
    return {m: {d for d in _imports(m, p, mods) if (m, d) not in PENDING}
            for m, p in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle as [a, b, ..., a], or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m):
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                return stack[stack.index(d):] + [d]
            if d not in state:
                c = visit(d)
                if c:
                    return c
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state:
            c = visit(m)
            if c:
                return c
    return None


def test_walker_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None


def test_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_eval_and_live_import_no_command_module():
    bad = [(m, d) for m, deps in import_graph().items()
           if m.startswith(("eval", "humanx_jax.live")) for d in deps if d in COMMANDS]
    assert not bad, bad


def test_loading_imports_no_training_loop():
    """The live server, the sweep and checkpoint loading import nothing from train/ (the
    results table, eval/table.py, trains its rows: that is its job)."""
    g = import_graph()
    for m in ("humanx_jax.live.loop", "humanx_jax.live.physics", "humanx_jax.live.server",
              "eval.sweep", "humanx_jax.planner.checkpoint", "humanx_jax.interaction",
              "humanx_jax.checkpoint"):
        assert not [d for d in g[m] if d.startswith("train")], m
    # the core and envs/ sit below train/ and eval/ (the command modules are faces, on top)
    assert not [(m, d) for m, deps in g.items()
                if m.startswith(("humanx_jax", "envs")) and m not in COMMANDS
                for d in deps if d.startswith(("train", "eval"))]
