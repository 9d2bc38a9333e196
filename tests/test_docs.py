"""The API reference: Sphinx builds it with warnings as errors (``make docs``), and every public class, function and
method of the package documents each of its parameters on a ``:param name:`` line of its own."""

import importlib
import inspect
import pkgutil
import re
import subprocess
import sys

import pytest

import sb3_robokoop
from tests.helpers import ROOT


def public_callables():
    """``(qualified name, callable, docstring)`` of every public function, class (its constructor, documented in
    the class docstring as SB3 does) and public method defined in the package."""
    for module_info in pkgutil.walk_packages(sb3_robokoop.__path__, "sb3_robokoop."):
        module = importlib.import_module(module_info.name)
        for name, obj in vars(module).items():
            if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
                continue
            if inspect.isfunction(obj):
                yield f"{module.__name__}.{name}", obj, obj.__doc__ or ""
            elif inspect.isclass(obj):
                if "__init__" in vars(obj):
                    yield f"{module.__name__}.{name}", obj.__init__, obj.__doc__ or ""
                for method_name, method in vars(obj).items():
                    if not method_name.startswith("_") and inspect.isfunction(method):
                        yield f"{module.__name__}.{name}.{method_name}", method, method.__doc__ or ""


def undocumented(function, docstring: str) -> list[str]:
    """The named parameters of ``function`` without a ``:param name:`` line, and the ``:param`` fields that name two
    parameters on one line."""
    named = [p.name for p in inspect.signature(function).parameters.values()
             if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    documented = set(re.findall(r"^\s*:param (\w+):", docstring, re.M))
    shared = re.findall(r":param \w+:[^\n]*:param \w+:", docstring)
    return [name for name in named if name not in documented] + shared


def test_every_public_parameter_is_documented_one_per_line():
    missing = {name: lacking for name, function, doc in public_callables() if (lacking := undocumented(function, doc))}
    assert missing == {}


def test_the_parameter_check_finds_a_missing_and_a_shared_parameter():
    def sample(alpha, beta, gamma=1):
        """Something.

        :param alpha: one. :param beta: two on one line.
        """

    assert undocumented(sample, sample.__doc__) == ["beta", "gamma", ":param alpha: one. :param beta:"]


def test_the_api_reference_builds_without_a_warning(tmp_path):
    pytest.importorskip("sphinx", reason="the 'docs' extra")
    out = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", str(ROOT / "docs"),
                          str(tmp_path / "html")], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    api = (tmp_path / "html" / "api" / "robokoop.html").read_text()
    assert "set_goal" in api and "closed_loop_spectral_radius" in api and "alpha_beta" in api
