"""The package's public API is declared and typed: every module has an ``__all__`` whose names
exist, every public function (and every public method of a public class) carries complete type
hints, and the package ships ``py.typed`` so type checkers read those hints."""

import importlib
import inspect
import pkgutil
from pathlib import Path

import cueball

PACKAGE = Path(cueball.__file__).resolve().parent
SKIP = {"cueball.__main__"}
# modules that need an optional extra: skipped only when that extra is not installed
OPTIONAL = {"cueball.env", "cueball.sb3", "cueball.rl", "cueball.serve"}


def _modules():
    """``(name, module)`` for the package and each of its modules, importable ones only."""
    names = ["cueball"] + sorted(m.name for m in pkgutil.walk_packages(cueball.__path__,
                                                                        "cueball."))
    for name in names:
        if name in SKIP:
            continue
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError:
            if name in OPTIONAL:
                continue
            raise
        yield name, module


def _unannotated(func) -> list[str]:
    """What ``func``'s signature lacks: each unannotated parameter, and the return."""
    try:
        signature = inspect.signature(func)
    except (TypeError, ValueError):  # a builtin or C function: nothing to read
        return []
    missing = [f"annotation of parameter {p.name!r}" for i, p in
               enumerate(signature.parameters.values())
               if p.annotation is inspect.Parameter.empty
               and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
               and not (i == 0 and p.name in ("self", "cls"))]
    if signature.return_annotation is inspect.Signature.empty:
        missing.append("return annotation")
    return missing


def _methods(cls):
    """``(name, function)`` for each public method, and ``__init__``, that ``cls`` itself
    defines (inherited ones are checked where they are defined)."""
    for name, attr in vars(cls).items():
        if name.startswith("_") and name != "__init__":
            continue
        if isinstance(attr, (staticmethod, classmethod)):
            attr = attr.__func__
        elif isinstance(attr, property):
            attr = attr.fget
        if inspect.isfunction(attr):
            yield name, attr


def test_every_module_is_found():
    names = {name for name, _ in _modules()}
    assert {"cueball", "cueball.world", "cueball.physics", "cueball.tasks.base"} <= names


def test_every_module_declares_its_api_with_complete_type_hints():
    problems = []
    for name, module in _modules():
        public = getattr(module, "__all__", None)
        if public is None:
            problems.append(f"{name}: missing __all__")
            continue
        for attr in public:
            if not hasattr(module, attr):
                problems.append(f"{name}.{attr}: missing (named in __all__, not defined)")
                continue
            obj = getattr(module, attr)
            if inspect.isfunction(obj):
                problems += [f"{name}.{attr}: missing {m}" for m in _unannotated(obj)]
            elif inspect.isclass(obj) and obj.__module__ == name:
                for meth, func in _methods(obj):
                    problems += [f"{name}.{attr}.{meth}: missing {m}"
                                 for m in _unannotated(func)]
    assert not problems, f"{len(problems)} API problem(s):\n  " + "\n  ".join(problems)


def test_the_package_is_marked_typed():
    assert (PACKAGE / "py.typed").is_file()
