"""The onboard side runs unchanged on the aircraft: it must never import the simulation."""

import ast
import re
from pathlib import Path

ONBOARD = Path(__file__).resolve().parents[1] / "cosim" / "onboard"


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against cosim.onboard
                parts = ["cosim", "onboard"][: max(0, 2 - (node.level - 1))]
                yield ".".join(parts + ([node.module] if node.module else []))
            else:
                yield node.module or ""


def test_onboard_never_imports_the_simulation():
    files = sorted(ONBOARD.glob("*.py"))
    assert len(files) >= 5, "expected the onboard modules"
    offenders = {f.name: m for f in files for m in _imports(f) if m == "cosim.sim" or m.startswith("cosim.sim.")
                 or m.startswith("cosim.bridges") or m in ("cosim.cosim", "cosim.world")}
    assert offenders == {}


def test_the_import_check_sees_a_forbidden_import(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("from ..sim import airframe\nimport cosim.sim.radio\n")
    assert list(_imports(bad)) == ["cosim.sim", "cosim.sim.radio"]


WALL_CLOCK = re.compile(r"\b(time\.(time|monotonic|perf_counter)(_ns)?|datetime\.(now|utcnow|today))\(")


def test_onboard_never_reads_the_wall_clock():
    # Only the real-link transport may (a real link's timeouts are real); the logic
    # takes the vehicle's clock.
    allowed = {"transport.py"}
    readers = sorted(f.name for f in ONBOARD.glob("*.py") if WALL_CLOCK.search(f.read_text()))
    assert set(readers) <= allowed, readers
    assert WALL_CLOCK.search("t0 = time.monotonic()")
