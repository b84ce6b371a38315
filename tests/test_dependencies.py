"""The package's own dependencies cover what its code imports.

``make run`` installs ``.[peers]`` and the Dockerfile plain ``.``, while the suite runs with the
test extras, so a module-level import of a test-only package would pass here and fail for a
user (it happened: the LLM imported scikit-learn while that was only a peers extra). Every
module-level import in ``shared/`` and ``services/`` must therefore come from the standard
library, the project itself or a core dependency; optional peers are imported inside the
function that needs them.
"""

from __future__ import annotations

import ast
import re
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

from sensorimotor_services.cli.user_errors import OPTIONAL_MODULES

ROOT = Path(__file__).resolve().parents[1]
FIRST_PARTY = {"sensorimotor", "sensorimotor_services"}


def _distributions(extra: str | None = None) -> set[str]:
    """Normalised names of the core dependencies, or of one optional extra."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    deps = project["dependencies"] if extra is None else project["optional-dependencies"][extra]
    return {_normal(re.split(r"[<>=!~;\[ ]", d, maxsplit=1)[0]) for d in deps}


def _normal(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _imports(path: Path, module_level: bool = True) -> set[str]:
    """Top-level package names imported at module level, or anywhere (inside functions too)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    names: set[str] = set()
    # module level: the statements of the body (TYPE_CHECKING blocks are not run-time imports)
    for node in tree.body if module_level else ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _not_provided(allowed: set[str], module_level: bool) -> list[str]:
    dists = packages_distributions()
    missing = []
    for folder in ("shared", "services"):
        for path in sorted((ROOT / folder).rglob("*.py")):
            for name in _imports(path, module_level):
                if name in sys.stdlib_module_names or name in FIRST_PARTY or name == "__future__":
                    continue
                provided = {_normal(d) for d in dists.get(name, [name])}
                if not provided & allowed:
                    missing.append(f"{path.relative_to(ROOT)}: {name} ({', '.join(provided)})")
    return missing


def test_module_level_imports_are_core_dependencies():
    missing = _not_provided(_distributions(), module_level=True)
    assert not missing, "imported at module level but not a core dependency:\n" + "\n".join(
        missing)


def test_every_other_import_is_core_or_a_peer():
    missing = _not_provided(_distributions() | _distributions("peers"), module_level=False)
    assert not missing, "imported but neither a core dependency nor a peer:\n" + "\n".join(
        missing)


def test_the_cli_can_name_the_extra_of_every_peer_only_import():
    # what is imported but not core must be a peer (above); the CLI's install hint must know it
    peer_only = {line.split(": ")[1].split(" ")[0]
                 for line in _not_provided(_distributions(), module_level=False)}
    assert peer_only <= set(OPTIONAL_MODULES), peer_only - set(OPTIONAL_MODULES)
    assert set(OPTIONAL_MODULES.values()) <= set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"])


def test_the_check_sees_an_import_that_is_not_a_dependency(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("import os\nfrom hypothesis import given\n\ndef f():\n    import gmr\n")
    assert _imports(module) == {"os", "hypothesis"}
    assert _imports(module, module_level=False) == {"os", "hypothesis", "gmr"}
    assert "hypothesis" not in _distributions() and "gmr" in _distributions("peers")
