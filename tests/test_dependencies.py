"""Every third-party module the code imports is a declared dependency of sb3-robokoop (setup.cfg), read from the
installed distribution's metadata: the package's own modules need the core requirements, the zoo route and the
experiment harness may use the ``zoo`` extra as well, and the tests the ``tests`` extra."""

import ast
import re
import sys
from importlib import metadata

import pytest

from tests.helpers import ROOT


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def declared(extras: tuple[str, ...]) -> set[str]:
    """The canonical names of the distributions sb3-robokoop requires: the core ones and those of ``extras``."""
    names = set()
    for requirement in metadata.requires("sb3-robokoop") or []:
        name = canonical(re.split(r"[\s<>=!~;\[(]", requirement, maxsplit=1)[0])
        marker = re.search(r"extra\s*==\s*['\"]([^'\"]+)['\"]", requirement)
        if marker is None or marker.group(1) in extras:
            names.add(name)
    return names


def imported_modules(files) -> dict[str, str]:
    """Top-level third-party module names imported anywhere in ``files`` (at module level or inside functions), each
    with one file that imports it."""
    local = {"sb3_robokoop", "custom_envs", "zoo_scripts", "tests", "__future__"}
    found = {}
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                modules = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                modules = [node.module]
            else:
                continue
            for module in modules:
                top = module.split(".")[0]
                if top not in sys.stdlib_module_names and top not in local:
                    found.setdefault(top, str(path.relative_to(ROOT)))
    return found


PACKAGE = [*(ROOT / "sb3_robokoop").rglob("*.py"), ROOT / "custom_envs.py"]
ZOO_ROUTE = [ROOT / "sb3_robokoop" / "zoo.py", *(ROOT / "zoo_scripts").glob("*.py")]


@pytest.mark.parametrize("files,extras", [
    ([path for path in PACKAGE if path not in ZOO_ROUTE], ()),
    (ZOO_ROUTE, ("zoo", "ray")),
    (list((ROOT / "tests").glob("*.py")), ("zoo", "ray", "tests")),
], ids=["package", "zoo route and harness", "tests"])
def test_every_imported_module_is_a_declared_dependency(files, extras):
    providers = metadata.packages_distributions()
    requirements = declared(extras)
    missing = {module: where for module, where in imported_modules(files).items()
               if not {canonical(dist) for dist in providers.get(module, [module])} & requirements}
    assert missing == {}, f"imported but not declared in setup.cfg (install_requires or the {extras} extras): {missing}"
