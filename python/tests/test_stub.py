"""The type stub says what the extension accepts and what ``help()``
shows: it declares exactly the extension's public callables, with their
parameters and docstrings (the Rust docs, which PyO3 makes ``__doc__``;
``RBMS_BLESS=1`` rewrites the stub's docstrings from them); its settings
TypedDicts list exactly the keyword settings ``fit`` and the built-in
domains take, with types their defaults have; and each ``Literal`` of
names lists exactly the names the core knows."""

from __future__ import annotations

import ast
import inspect
import os
import re
import types
from pathlib import Path
from typing import Dict, List, Tuple

import pytest

import rbms
from rbms import _native

STUB = Path(rbms.__file__).with_name("_native.pyi")

#: The stub in the source tree, which ``RBMS_BLESS=1`` rewrites.
SOURCE_STUB = Path(__file__).resolve().parents[1] / "rbms" / "_native.pyi"


def _stub() -> ast.Module:
    assert STUB.is_file(), f"the installed package has no stub at {STUB}"
    return ast.parse(STUB.read_text())


def _is_type_only(node: ast.ClassDef) -> bool:
    """A stub class with no runtime counterpart: a TypedDict or Protocol."""
    return any(ast.unparse(b) in ("TypedDict", "Protocol") for b in node.bases)


def _stub_defs(tree: ast.Module) -> Dict[str, ast.AST]:
    """The stub's public functions, classes and their public methods and
    properties, by qualified name."""
    out: Dict[str, ast.AST] = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and not node.name.startswith("_"):
            out[node.name] = node
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_") and not _is_type_only(node):
            out[node.name] = node
            for item in node.body:
                if isinstance(item, ast.FunctionDef) and not item.name.startswith("_"):
                    out[f"{node.name}.{item.name}"] = item
    return out


def _runtime_defs() -> Dict[str, object]:
    """The extension's public functions, classes and their public methods
    and properties, by qualified name."""
    out: Dict[str, object] = {}
    for name in dir(_native):
        obj = getattr(_native, name)
        if name.startswith("_") or isinstance(obj, types.ModuleType):
            continue
        out[name] = obj
        if isinstance(obj, type):
            for key in vars(obj):
                if not key.startswith("_"):
                    member = inspect.getattr_static(obj, key)
                    out[f"{name}.{key}"] = member.__func__ if isinstance(member, staticmethod) else member
    return out


def _docstring_literal(doc: str, indent: str) -> str:
    """``doc`` as a triple-quoted literal whose body is indented by ``indent``."""
    assert '"""' not in doc and "\\" not in doc, doc
    lines = doc.split("\n")
    if len(lines) == 1:
        return f'"""{doc}"""'
    rest = "\n".join(indent + line if line else "" for line in lines[1:])
    return f'"""{lines[0]}\n{rest}\n{indent}"""'


def _bless(source: str, docs: Dict[str, str]) -> str:
    """``source`` (the stub) with each definition's docstring replaced by
    ``docs[name]`` (a ``...`` body becomes the docstring)."""
    tree = ast.parse(source)
    edits: List[Tuple[int, int, int, int, str, str]] = []
    for name, node in _stub_defs(tree).items():
        if name not in docs:
            continue
        first = node.body[0]
        if not (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)):
            raise AssertionError(f"{name}: the stub's body must start with a docstring or `...`")
        indent = " " * (node.col_offset + 4)
        edits.append((first.lineno, first.col_offset, first.end_lineno, first.end_col_offset, indent, docs[name]))
    lines = source.splitlines(keepends=True)
    for lineno, col, end_lineno, end_col, indent, doc in sorted(edits, reverse=True):
        head = lines[lineno - 1][:col]
        if head.strip():  # `def f(): ...`: the docstring goes on a line of its own
            head = head.rstrip() + "\n" + indent
        tail = lines[end_lineno - 1][end_col:]
        lines[lineno - 1 : end_lineno] = [head + _docstring_literal(doc, indent) + tail]
    return "".join(lines)


def test_the_stub_declares_exactly_the_extensions_public_callables():
    """Every public function, class, method and property of the extension
    is in the stub, and the stub declares nothing the extension lacks."""
    stub, runtime = _stub_defs(_stub()), _runtime_defs()
    assert sorted(set(runtime) - set(stub)) == [], "missing from the stub"
    assert sorted(set(stub) - set(runtime)) == [], "in the stub but not in the extension"
    for name, node in stub.items():
        is_property = isinstance(node, ast.FunctionDef) and any(
            ast.unparse(d) == "property" for d in node.decorator_list
        )
        is_field = isinstance(runtime[name], (types.GetSetDescriptorType, types.MemberDescriptorType))
        assert is_property == is_field, f"{name}: a property in one and not in the other"


def test_every_public_callable_has_the_stubs_docstring():
    """``help()`` shows the prose the stub shows: each public callable of
    the extension has a non-empty ``__doc__`` (its Rust docs) equal to its
    docstring in the stub. ``RBMS_BLESS=1`` rewrites the source stub's
    docstrings from the extension instead of failing."""
    runtime = _runtime_defs()
    docs = {name: inspect.cleandoc(getattr(obj, "__doc__", None) or "") for name, obj in runtime.items()}
    undocumented = sorted(name for name, doc in docs.items() if not doc)
    assert undocumented == [], "public callables without a docstring in the Rust source"
    if os.environ.get("RBMS_BLESS"):
        SOURCE_STUB.write_text(_bless(SOURCE_STUB.read_text(), docs))
    stub = _stub_defs(_stub())
    stale = [
        f"{name}:\n  extension: {docs[name]!r}\n  stub:      {ast.get_docstring(node)!r}"
        for name, node in stub.items()
        if name in docs and ast.get_docstring(node) != docs[name]
    ]
    assert not stale, "stub docstrings differ from the extension's (RBMS_BLESS=1 rewrites them):\n" + "\n".join(stale)


def _stub_parameters(node: ast.FunctionDef) -> List[Tuple[str, str, object]]:
    """``(kind, name, default)`` of each parameter (without ``self``);
    ``default`` is ``inspect.Parameter.empty`` where there is none."""
    a = node.args
    positional = a.posonlyargs + a.args
    defaults = [inspect.Parameter.empty] * (len(positional) - len(a.defaults)) + [
        ast.literal_eval(d) for d in a.defaults
    ]
    out = [("POSITIONAL_OR_KEYWORD", p.arg, d) for p, d in zip(positional, defaults)]
    if a.vararg:
        out.append(("VAR_POSITIONAL", a.vararg.arg, inspect.Parameter.empty))
    for p, d in zip(a.kwonlyargs, a.kw_defaults):
        out.append(("KEYWORD_ONLY", p.arg, inspect.Parameter.empty if d is None else ast.literal_eval(d)))
    if a.kwarg:
        out.append(("VAR_KEYWORD", a.kwarg.arg, inspect.Parameter.empty))
    return [p for p in out if p[1] != "self"]


def _runtime_parameters(obj) -> List[Tuple[str, str, object]]:
    """The same of a callable's text signature (a default PyO3 could not
    spell, a Rust constant, is ``...``)."""
    out = []
    for p in inspect.signature(obj).parameters.values():
        if p.name == "self":
            continue
        kind = "POSITIONAL_OR_KEYWORD" if p.kind == p.POSITIONAL_ONLY else p.kind.name
        out.append((kind, p.name, p.default))
    return out


def test_the_stubs_signatures_are_the_extensions():
    """Each function's and method's parameters in the stub have the
    extension's names, kinds and order, and its defaults where the
    extension's signature spells them; a class with a constructor has an
    ``__init__`` with the constructor's parameters."""
    runtime = _runtime_defs()
    checked = 0
    for name, node in _stub_defs(_stub()).items():
        obj = runtime[name]
        if isinstance(node, ast.ClassDef):
            init = [n for n in node.body if isinstance(n, ast.FunctionDef) and n.name == "__init__"]
            has_signature = getattr(obj, "__text_signature__", None) is not None
            assert bool(init) == has_signature, f"{name}: __init__ in the stub iff a constructor"
            if not init:
                continue
            node = init[0]
        elif isinstance(obj, (types.GetSetDescriptorType, types.MemberDescriptorType)):
            continue
        ours, theirs = _stub_parameters(node), _runtime_parameters(obj)
        assert [p[:2] for p in ours] == [p[:2] for p in theirs], name
        for (_, param, stub_default), (_, _, default) in zip(ours, theirs):
            if default is not Ellipsis:
                assert stub_default == default, f"{name}({param}): default {stub_default!r} != {default!r}"
        checked += 1
    assert checked >= 20


def test_every_pure_python_name_is_documented():
    """The public names the package defines in Python (the base classes,
    ``Param``, ``Task``, the errors, ``make_env``) carry their docstrings
    themselves, and so do the methods a user overrides."""
    for name in rbms.__all__:
        obj = getattr(rbms, name)
        if getattr(obj, "__module__", "") == "rbms._native":
            continue
        assert inspect.getdoc(obj), name
    for method in (rbms.ModelClass.predict, rbms.PolicyClass.act):
        assert inspect.getdoc(method), method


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


def test_accept_rules_are_the_accept_literal_and_what_fit_takes(car, car_data):
    """`accept_rules()` lists the rules the core knows, as the stub's
    `AcceptRule` does, and `fit` refuses a name not among them."""
    assert rbms.accept_rules() == _literal("AcceptRule")
    with pytest.raises(ValueError) as bad:
        rbms.fit(car, car_data, method="rbms", accept="no-such-rule")
    assert sorted(_known(bad.value)) == sorted(rbms.accept_rules())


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


def _typed_dict(name: str) -> Dict[str, ast.expr]:
    """The annotations of the stub's ``class name(TypedDict)``, by key."""
    (node,) = [n for n in _stub().body if isinstance(n, ast.ClassDef) and n.name == name]
    return {n.target.id: n.annotation for n in node.body if isinstance(n, ast.AnnAssign)}


def _holds(annotation: ast.expr, value) -> bool:
    """Whether ``value`` is of the stub's type ``annotation`` (the few forms
    the settings use: float, int, bool, Optional, Sequence and the stub's
    own string Literals)."""
    text = ast.unparse(annotation)
    if text == "float":
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if text == "int":
        return isinstance(value, int) and not isinstance(value, bool)
    if text == "bool":
        return isinstance(value, bool)
    if text.startswith("Optional["):
        return value is None or _holds(annotation.slice, value)
    if text.startswith("Sequence["):
        return isinstance(value, (list, tuple)) and all(_holds(annotation.slice, v) for v in value)
    return value in _literal(text)


def test_the_domain_settings_typed_dict_is_every_built_in_domains_settings():
    """``DomainSettings`` lists exactly the settings the built-in domains
    take, and each domain's default of each is of the declared type (so a
    key means one type in every domain that has it)."""
    annotations = _typed_dict("DomainSettings")
    defaults = {name: rbms.Domain(name).settings for name in rbms.domains()}
    assert sorted(annotations) == sorted({key for settings in defaults.values() for key in settings})
    for name, settings in defaults.items():
        for key, value in settings.items():
            assert _holds(annotations[key], value), f"{name}.{key} = {value!r} is not {ast.unparse(annotations[key])}"
    assert _literal("DomainName") == rbms.domains()
    domain_init = _stub_defs(_stub())["Domain"]
    (init,) = [n for n in domain_init.body if isinstance(n, ast.FunctionDef) and n.name == "__init__"]
    assert ast.unparse(init.args.kwarg.annotation) == "Unpack[DomainSettings]"


@pytest.mark.parametrize("domain, setting, literal", [("cart-pole", "wind_form", "WindForm"),
                                                      ("mountain-car", "unvisited", "UnvisitedRule")])
def test_each_domain_choice_literal_lists_the_names_the_core_knows(domain, setting, literal):
    with pytest.raises(rbms.SettingsError) as bad:
        rbms.Domain(domain, **{setting: "no-such-name"})
    assert sorted(_known(bad.value)) == sorted(_literal(literal)), str(bad.value)


def test_the_stub_types_no_setting_as_any():
    """No settings parameter or settings property of the stub is ``Any``."""
    for name, node in _stub_defs(_stub()).items():
        if isinstance(node, ast.FunctionDef):
            kwarg = node.args.kwarg
            if kwarg is not None:
                assert "Any" not in ast.unparse(kwarg.annotation), name
            if "settings" in name:
                assert "Any" not in ast.unparse(node.returns), name
