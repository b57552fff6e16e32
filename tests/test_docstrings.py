"""The public API's docstrings document every parameter and name none that does not exist.

In the manner of python-control's ``docstrings_test.py``: the objects are ``formationkit.__all__``, the
builders of the registered plant kinds and the classes of the registered plants and protocols (and chapter 2's and 3's
laws), with their public methods.  A docstring is parsed with numpydoc; a function's ``Parameters`` (and ``Other Parameters``)
must name exactly its signature's parameters, and a dataclass's or pydantic model's ``Attributes`` (or
``Parameters``) exactly its fields.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import pkgutil

import pydantic
import pytest
from numpydoc.docscrape import NumpyDocString

import formationkit
import formationkit.plants
import formationkit.protocols
from formationkit.plants import registry as plant_registry
from formationkit.plants.base import Plant
from formationkit.protocols.base import Protocol
from formationkit.synthesis import protocols as protocol_registry


def _vehicle_and_law_classes() -> list[type]:
    """The plant and protocol classes (structural :class:`Plant` and :class:`Protocol` types): the classes of
    ``formationkit.plants`` and ``formationkit.protocols`` with a right-hand side ``derivative``."""
    found = {}
    for package in (formationkit.plants, formationkit.protocols):
        for info in pkgutil.iter_modules(package.__path__, package.__name__ + "."):
            module = importlib.import_module(info.name)
            for cls in vars(module).values():
                if (
                    inspect.isclass(cls)
                    and cls.__module__ == module.__name__
                    and cls not in (Plant, Protocol)
                    and inspect.isfunction(getattr(cls, "derivative", None))
                ):
                    found[f"{cls.__module__}.{cls.__qualname__}"] = cls
    return [found[k] for k in sorted(found)]


def _public_objects() -> dict[str, object]:
    """Qualified name -> object, for every object whose docstring is checked."""
    roots: list[object] = []
    for name in formationkit.__all__:
        obj = getattr(formationkit, name)
        if inspect.isclass(obj) and issubclass(obj, Exception):
            continue  # an exception's docstring says when it is raised; it takes a message only
        roots.append(obj)
    for kind in plant_registry.registered_kinds():  # every builder of every chapter
        entry = plant_registry.plant_entry(kind, where="test")
        builders = (entry.build, entry.build_point, entry.build_ground, entry.build_path_leader)
        roots += [b for b in builders if b is not None and b not in roots]
    roots += [protocol_registry.protocol_entry(kind).build for kind in protocol_registry.registered_protocols()]
    roots += _vehicle_and_law_classes()
    objects = {}
    for obj in roots:
        objects[f"{obj.__module__}.{obj.__qualname__}"] = obj
        if inspect.isclass(obj):
            for member, value in vars(obj).items():
                if member.startswith("_"):
                    continue
                function = value.__func__ if isinstance(value, classmethod | staticmethod) else value
                if inspect.isfunction(function):
                    objects[f"{obj.__module__}.{obj.__qualname__}.{member}"] = function
    return objects


OBJECTS = _public_objects()


def _fields(cls: type) -> set[str] | None:
    if dataclasses.is_dataclass(cls):
        return {f.name for f in dataclasses.fields(cls)}
    if issubclass(cls, pydantic.BaseModel):
        return set(cls.model_fields)
    return None


def _signature_parameters(obj) -> set[str]:
    try:
        signature = inspect.signature(obj)
    except (TypeError, ValueError):
        return set()
    return {
        p.name
        for p in signature.parameters.values()
        if p.name not in ("self", "cls") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    }


def _documented(doc: NumpyDocString, *sections: str) -> set[str]:
    names = set()
    for section in sections:
        for item in doc[section]:
            names |= {n.strip().lstrip("*") for n in item.name.split(",") if n.strip()}
    return names


def test_there_is_a_public_api_to_check():
    assert len(OBJECTS) > 60
    assert "formationkit.synthesis.plan.design" in OBJECTS


@pytest.mark.parametrize("name", sorted(OBJECTS))
def test_docstring_documents_exactly_the_parameters(name):
    obj = OBJECTS[name]
    text = inspect.getdoc(obj)
    assert text, f"{name} has no docstring"
    doc = NumpyDocString(text)
    if inspect.isclass(obj) and (fields := _fields(obj)) is not None:
        expected, sections = {f for f in fields if not f.startswith("_")}, ("Attributes", "Parameters")
    elif inspect.isclass(obj):
        init = obj.__dict__.get("__init__")
        expected = _signature_parameters(init) if init is not None else set()
        sections = ("Parameters", "Other Parameters")
    else:
        expected, sections = _signature_parameters(obj), ("Parameters", "Other Parameters")
    documented = _documented(doc, *sections)
    missing, stale = expected - documented, documented - expected
    assert not missing, f"{name}: parameters not documented: {sorted(missing)}"
    assert not stale, f"{name}: documented but not parameters: {sorted(stale)}"
