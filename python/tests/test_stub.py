"""The type stub says what the extension accepts: its settings TypedDict
lists exactly the keyword settings ``fit`` takes, in order, and each
``Literal`` of names lists exactly the names the core knows."""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

import rbms

STUB = Path(rbms.__file__).with_name("_native.pyi")


def _stub() -> ast.Module:
    assert STUB.is_file(), f"the installed package has no stub at {STUB}"
    return ast.parse(STUB.read_text())


def _literal(name: str) -> list:
    """The strings of the stub's ``name = Literal[...]``."""
    for node in _stub().body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == name for t in node.targets):
            values = node.value.slice
            elements = values.elts if isinstance(values, ast.Tuple) else [values]
            return [ast.literal_eval(e) for e in elements]
    raise AssertionError(f"the stub defines no {name}")


def _known(error: Exception) -> list:
    """The names an error message lists as known (``(known: a, b)`` from
    rbms, or serde's ``expected `a` or `b```)."""
    text = str(error)
    known = re.search(r"\(known: ([^)]*)\)", text)
    if known:
        return [k.strip() for k in known.group(1).split(",")]
    expected = text[text.index("expected"):]
    return re.findall(r"`([^`]+)`", expected)


def test_the_settings_typed_dict_is_fits_keyword_settings():
    (settings,) = [n for n in _stub().body if isinstance(n, ast.ClassDef) and n.name == "FitSettings"]
    keys = [n.target.id for n in settings.body if isinstance(n, ast.AnnAssign)]
    assert keys == rbms.fit_settings()
    fit = [n for n in _stub().body if isinstance(n, ast.FunctionDef) and n.name == "fit"][0]
    assert ast.unparse(fit.args.kwarg.annotation) == "Unpack[FitSettings]"


@pytest.mark.parametrize("setting, literal", [("accept", "AcceptRule"), ("search", "SearchName"),
                                              ("on_exhausted", "ExhaustionRule")])
def test_each_choice_literal_lists_the_names_the_core_knows(car, car_data, setting, literal):
    with pytest.raises(ValueError) as bad:
        rbms.fit(car, car_data, method="rbms", **{setting: "no-such-name"})
    assert sorted(_known(bad.value)) == sorted(_literal(literal)), str(bad.value)


def test_the_method_literal_is_every_method_and_alias(car, car_data):
    names = _literal("MethodName")
    with pytest.raises(ValueError) as bad:
        rbms.fit(car, car_data, method="no-such-method")
    assert set(_known(bad.value)) == set(rbms.methods()) <= set(names)
    for alias in set(names) - set(rbms.methods()):
        try:
            rbms.fit(car, car_data, method=alias, budget=1, restarts=0)
        except ValueError as e:
            assert "unknown method" not in str(e), alias
