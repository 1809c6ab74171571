"""The architecture, checked on the source: two worlds, MAVLink bytes the only door, rooms inside each.

Read from the import statements of every module (function-level imports
included: a lazy import is still a dependency; `if TYPE_CHECKING:` blocks
excluded: they are annotations). Each rule names who may not import whom; the
checker runs on a synthetic tree too, so a wrong import is shown to fail.
"""

import ast
import re
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "cosim"

SHARED = ("cosim.errors", "cosim.geo", "cosim.frames", "cosim.probe_ies", "cosim.checks", "cosim.yamlpath", "cosim.signing")

# (importer prefix, forbidden prefixes, why). A prefix matches the module and its children.
RULES = (
    ("cosim.onboard", ("cosim.sim", "cosim.bridges", "cosim.app", "cosim.cosim", "cosim.world", "cosim.scenario",
                       "cosim.endurance"), "the onboard side runs unchanged on the aircraft"),
    ("cosim.onboard.locate", ("cosim.onboard.mavlink", "cosim.onboard.radio", "cosim.onboard.mission",
                              "pymavlink"), "the locator takes numbers: it speaks no MAVLink and reads no capture"),
    ("cosim.onboard.radio", ("cosim.onboard.mavlink", "cosim.onboard.locate", "cosim.onboard.mission", "pymavlink"),
     "the frame readers neither command nor locate"),
    ("cosim.onboard.mavlink", ("cosim.onboard.radio", "cosim.onboard.locate", "cosim.onboard.mission"),
     "the command layer knows no radio and no locator"),
    ("cosim.sim", ("cosim.onboard", "cosim.bridges", "cosim.app", "cosim.cosim", "cosim.world", "cosim.scenario"),
     "the world meets the onboard side only through MAVLink bytes and frames"),
    ("cosim.sim.radio", ("cosim.sim.flight", "cosim.sim.mavlink", "jsbsim", "pymavlink"), "nothing in the radio flies"),
    ("cosim.sim.flight", ("cosim.sim.radio", "cosim.sim.mavlink", "pymavlink"),
     "the aircraft flies; it speaks no MAVLink and hears no phone"),
    ("cosim.sim.mavlink", ("cosim.sim.radio",), "the vehicle endpoint wraps the aircraft, not the radio"),
    ("cosim.bridges", ("cosim.onboard", "cosim.app", "cosim.sim.radio", "cosim.sim.mavlink"),
     "a bridge gives a real autopilot our airframe, nothing more"),
    *((m, ("cosim.onboard", "cosim.sim", "cosim.bridges", "cosim.app", "cosim.cosim", "cosim.world",
           "cosim.scenario", "cosim.endurance"), "shared records and helpers depend on nothing else") for m in SHARED),
)


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking_lines(tree) -> set[int]:
    lines = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            for sub in node.body:
                lines.update(range(sub.lineno, (sub.end_lineno or sub.lineno) + 1))
    return lines


def imports_of(path: Path, module: str) -> set[str]:
    """Absolute names of the modules `path` (module `module`) imports, relative imports resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    skip = _type_checking_lines(tree)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    out = set()
    for node in ast.walk(tree):
        if getattr(node, "lineno", None) in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(up + ([node.module] if node.module else []))
            out.add(base)
            # `from cosim.onboard import mission` imports the module cosim.onboard.mission
            out.update(f"{base}.{alias.name}" for alias in node.names)
    return out


def import_graph(root: Path) -> dict[str, set[str]]:
    """module -> the modules of this package it imports."""
    modules = {_module_name(p, root): p for p in root.rglob("*.py")}
    return {m: {i for i in imports_of(p, m) if i in modules and i != m} for m, p in modules.items()}


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def rule_violations(root: Path) -> list[str]:
    """Every import that breaks a rule, as 'importer -> imported: why'."""
    modules = {_module_name(p, root): p for p in root.rglob("*.py")}
    found = []
    for m, p in sorted(modules.items()):
        for imported in sorted(imports_of(p, m)):
            for importer, forbidden, why in RULES:
                if _under(m, importer) and any(_under(imported, f) for f in forbidden):
                    found.append(f"{m} -> {imported}: {why}")
        if not _under(m, "cosim.app") and m != "cosim.__main__":
            found += [f"{m} -> {i}: only the commands use the commands" for i in sorted(imports_of(p, m))
                      if _under(i, "cosim.app")]
    return sorted(set(found))


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles (strongly connected components of more than one module, or a self-loop)."""
    index, low, stack, on, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_tree_keeps_every_rule():
    assert rule_violations(PACKAGE) == []


def test_no_module_imports_one_that_imports_it_back():
    assert cycles(import_graph(PACKAGE)) == []


def test_every_package_says_what_lives_there_and_what_it_may_import():
    for init in PACKAGE.rglob("__init__.py"):
        doc = ast.get_docstring(ast.parse(init.read_text())) or ""
        assert len(doc.splitlines()) >= 3, f"{init.relative_to(PACKAGE.parent)} needs a docstring of a few lines"


def test_the_rooms_exist():
    rooms = {p.relative_to(PACKAGE).as_posix() for p in PACKAGE.glob("*/*/__init__.py")}
    assert rooms >= {"onboard/mavlink/__init__.py", "onboard/radio/__init__.py", "onboard/locate/__init__.py",
                     "sim/flight/__init__.py", "sim/radio/__init__.py", "sim/mavlink/__init__.py"}


def _synthetic(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "cosim"
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for d in [root, *[p for p in root.rglob("*") if p.is_dir()]]:
        (d / "__init__.py").touch()
    return root


def test_the_checker_sees_a_wrong_import_in_a_synthetic_tree(tmp_path):
    root = _synthetic(tmp_path, {
        "onboard/locate/planner.py": "from ..mavlink import link\n",  # the locator speaks MAVLink
        "onboard/mavlink/link.py": "import numpy\n",
        "sim/radio/channel.py": "def f():\n    from cosim.sim.flight import airframe\n",  # the radio flies
        "sim/flight/airframe.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from cosim.sim.radio import channel\n",
        "onboard/mission.py": "from cosim.sim.flight.airframe import Airframe\n",  # the onboard side reaches into the world
        "geo.py": "from cosim import world\n",
        "world.py": "import cosim.app.cli\n",
        "app/cli.py": "",
    })
    found = rule_violations(root)
    assert any(v.startswith("cosim.onboard.locate.planner -> cosim.onboard.mavlink") for v in found)
    assert any(v.startswith("cosim.sim.radio.channel -> cosim.sim.flight") for v in found)
    assert any(v.startswith("cosim.onboard.mission -> cosim.sim.flight.airframe") for v in found)
    assert any(v.startswith("cosim.geo -> cosim.world") for v in found)
    assert any(v.startswith("cosim.world -> cosim.app.cli") for v in found)
    # an annotation-only import is not a dependency
    assert not any(v.startswith("cosim.sim.flight.airframe") for v in found)


def test_the_checker_sees_an_import_cycle_in_a_synthetic_tree(tmp_path):
    root = _synthetic(tmp_path, {
        "sim/flight/airframe.py": "from cosim.sim.flight.trim import trim_point\n",
        "sim/flight/trim.py": "def solve():\n    from cosim.sim.flight.airframe import FT_M\n",
        "sim/flight/units.py": "",
    })
    assert cycles(import_graph(root)) == [["cosim.sim.flight.airframe", "cosim.sim.flight.trim"]]
    (root / "sim/flight/trim.py").write_text("from cosim.sim.flight.units import FT_M\n")
    assert cycles(import_graph(root)) == []


WALL_CLOCK = re.compile(r"\b(time\.(time|monotonic|perf_counter)(_ns)?|datetime\.(now|utcnow|today))\(")


def test_onboard_never_reads_the_wall_clock():
    # Only the real-link transport may (a real link's timeouts are real); the logic
    # takes the vehicle's clock.
    allowed = {"onboard/mavlink/transport.py"}
    readers = sorted(f.relative_to(PACKAGE).as_posix() for f in (PACKAGE / "onboard").rglob("*.py")
                     if WALL_CLOCK.search(f.read_text()))
    assert set(readers) <= allowed, readers
    assert WALL_CLOCK.search("t0 = time.monotonic()")
