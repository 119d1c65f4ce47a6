"""The package's structure: which modules may import which, and how large a module grows.

Read from the source (every import, at module level or inside a function), so a lazy import
cannot hide a dependency: the floors run auv_gym <- safety <- agents, the drawing sits beside
the control package and never inside it, and no module imports itself back through others.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("auv_gym", "safety", "agents")


def imported_modules(path: Path) -> set[str]:
    """Every module ``path`` imports, at any depth: ``import a.b`` gives ``a.b``, ``from a
    import b`` gives ``a`` and ``a.b`` (``b`` may be a module)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def package_modules() -> dict[str, Path]:
    """Module name -> file, for every module of the three packages."""
    out = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def test_no_module_imports_itself_back_through_others():
    modules = package_modules()
    graph = {m: (imported_modules(p) & set(modules)) - {m} for m, p in modules.items()}

    def reach(start: str) -> set[str]:
        seen, todo = set(), list(graph[start])
        while todo:
            m = todo.pop()
            if m not in seen:
                seen.add(m)
                todo.extend(graph[m])
        return seen

    circles = sorted(m for m in graph if m in reach(m))
    assert not circles, f"import circles through {circles}"


def test_each_module_stays_a_room_a_reader_can_hold():
    long = {str(p.relative_to(ROOT)): n for p in package_modules().values()
            if (n := len(p.read_text().splitlines())) > 600}  # fmt: skip
    assert not long, f"modules over 600 lines: {long}"


def test_the_safety_package_imports_no_drawing() -> None:
    """Viz sits beside control: safety/ emits what it did and imports neither matplotlib nor
    the renderer nor agents, not even inside a function."""
    for path in sorted((ROOT / "safety").glob("*.py")):
        bad = {
            m
            for m in imported_modules(path)
            if m.split(".")[0] in ("matplotlib", "agents") or m.startswith("auv_gym.render")
        }
        assert not bad, f"{path.name} imports {sorted(bad)}"


def test_the_render_package_imports_nothing_of_the_env() -> None:
    """The env imports the renderer; the renderer gets the env's state and frame rate as
    arguments, so no module of auv_gym.render imports auv_gym.env, not even in a function."""
    paths = sorted((ROOT / "auv_gym" / "render").glob("*.py"))
    assert {p.name for p in paths} >= {"__init__.py", "frame.py", "layout.py", "scene.py"}
    for path in paths:
        bad = {m for m in imported_modules(path) if m.startswith("auv_gym.env")}
        assert not bad, f"{path.name} imports {sorted(bad)}"


def test_paper_and_video_import_no_circle() -> None:
    """agents.paper imports agents.video; only the README's GIF script imports the paper
    back, and no module of the packages or the benchmarks imports that script (its tests
    do)."""
    paper_side = [*sorted((ROOT / "agents" / "video").glob("*.py")), ROOT / "agents/overlay.py"]
    for path in paper_side:
        if path.name != "readme_gif.py":
            assert "agents.paper" not in imported_modules(path), path
    for path in (p for d in ("agents", "auv_gym", "safety", "benchmarks")
                 for p in (ROOT / d).rglob("*.py")):  # fmt: skip
        assert "agents.video.readme_gif" not in imported_modules(path), path
    proc = subprocess.run(
        [sys.executable, "-c", "import sys, agents.paper, agents.video; "
         "print(sorted(m for m in sys.modules if m.startswith('agents.video')))"],
        capture_output=True, text=True, check=True, timeout=120,
    )  # fmt: skip
    assert "readme_gif" not in proc.stdout and "agents.video.recorder" in proc.stdout
