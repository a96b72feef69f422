"""The code inputs of a workflow rule: the package's source files its stage module runs.

Snakemake tracks a rule's command text, not the code behind it; a rule lists as inputs
the source files of its entry module (e.g. ``validation``, ``plots.online``) and of every
in-package module that module imports, transitively, with the ``__init__.py`` of each
package on the way (``mhd_repro/__init__.py`` loads ``numerics.py``, so every rule gets
both). An edit of a module then reruns the rules that import it and nothing else.

The closure is static: each file is parsed with ``ast`` and never imported, so the
Snakefile stays fast and reads the checkout's own ``src`` (not the installed package's).
Every ``import`` statement counts, also one inside a function.
"""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = "mhd_repro"


def module_file(module: str, src: Path | str = "src") -> Path | None:
    """The source file of ``module`` (a dotted name, ``mhd_repro.`` first) under ``src``,
    or None if it is not a module of the package (e.g. a function's name)."""
    parts = module.split(".")
    if parts[0] != PACKAGE:
        return None
    base = Path(src).joinpath(*parts)
    if base.with_suffix(".py").is_file():
        return base.with_suffix(".py")
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    return None


def imported_names(module: str, path: Path) -> set[str]:
    """Dotted names ``module`` (source ``path``) imports from the package: the modules of
    its ``import`` statements and, for ``from x import y``, both ``x`` and ``x.y``."""
    tree = ast.parse(path.read_text(), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split(".")
                base = ".".join(parts[:len(parts) - (node.level - 1)])
                base = f"{base}.{node.module}" if node.module else base
            else:
                base = node.module or ""
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
    return {name for name in names if name == PACKAGE or name.startswith(PACKAGE + ".")}


def import_closure(entry: str, src: Path | str = "src") -> set[str]:
    """Modules ``entry`` (e.g. "plots.online") runs: itself, what it imports from the
    package, transitively, and the packages they sit in (their ``__init__``)."""
    start = f"{PACKAGE}.{entry}"
    if module_file(start, src) is None:
        raise ValueError(f"no module {start} under {src}")
    seen: set[str] = set()
    todo = [start]
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        seen.add(module)
        parts = module.split(".")
        todo.extend(".".join(parts[:i]) for i in range(1, len(parts)))   # its packages
        path = module_file(module, src)
        todo.extend(name for name in imported_names(module, path)
                    if name not in seen and module_file(name, src) is not None)
    return seen


def code_inputs(entry: str, src: Path | str = "src") -> list[str]:
    """The source files of ``import_closure(entry)``, sorted, as paths under ``src``."""
    return sorted(module_file(module, src).as_posix()
                  for module in import_closure(entry, src))


SECTIONS_NAME = "CONFIG_SECTIONS"
"""The module-level tuple in which a stage module declares the config sections it reads."""


def declared_sections(entry: str, src: Path | str = "src") -> tuple[str, ...]:
    """The config sections stage module ``entry`` declares in ``CONFIG_SECTIONS``, read
    statically: a tuple of strings and of starred tuples named in ``mhd_repro.config``
    (``(*PLANT_SECTIONS, "seed")``). A rule tracks exactly these as params."""
    path = module_file(f"{PACKAGE}.{entry}", src)
    if path is None:
        raise ValueError(f"no module {PACKAGE}.{entry} under {src}")
    node = _assigned(path, SECTIONS_NAME)
    if node is None:
        raise ValueError(f"{path} declares no {SECTIONS_NAME}")
    names: list[str] = []
    for element in node.elts:
        if isinstance(element, ast.Starred) and isinstance(element.value, ast.Name):
            shared = _assigned(module_file(f"{PACKAGE}.config", src), element.value.id)
            if shared is None:
                raise ValueError(f"{path}: {element.value.id} is not a tuple of config.py")
            names.extend(ast.literal_eval(shared))
        else:
            names.append(ast.literal_eval(element))
    return tuple(names)


def _assigned(path: Path, name: str) -> ast.Tuple | None:
    """The tuple literal assigned to ``name`` at the top of module ``path``."""
    for node in ast.parse(path.read_text(), str(path)).body:
        target = getattr(node, "target", None) or (node.targets[0] if isinstance(node, ast.Assign)
                                                   else None)
        if isinstance(target, ast.Name) and target.id == name and isinstance(node.value, ast.Tuple):
            return node.value
    return None
