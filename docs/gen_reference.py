"""The reference generated from the code: every experiment-spec field and every CLI command.

The spec's fields come from its stage dataclasses (:func:`worlds.config.stage`): type and
default from the class, the description from the ``Args:`` section of its docstring, the
unit from the description's ``(m)``-style note or the name's suffix. The commands and
options come from typer's click tree. ``mkdocs build`` runs this file (the ``gen-files``
plugin in ``docs/mkdocs.yml``) to write ``reference/spec.md`` and ``reference/cli.md``;
``tests/test_docs.py`` imports it to fail on a field or an option without a description.
"""

from __future__ import annotations

import dataclasses
import re
import typing
from collections.abc import Iterator
from dataclasses import dataclass

import typer

from testbed.experiments.spec import ExperimentConfig

SUFFIX_UNITS = {
    "_m": "m",
    "_s": "s",
    "_rad": "rad",
    "_deg": "deg",
    "_mps": "m/s",
    "_radps": "rad/s",
    "_hz": "Hz",
    "_m2": "m²",
}
_UNIT_NOTE = re.compile(r"\(([^()]{1,12})\)\s*\.?\s*$")
_ARG = re.compile(r"^(\w+)(?: \([^)]*\))?: (.*)$")


@dataclass(frozen=True)
class FieldDoc:
    """One spec field: dotted name, type, default, unit and description ("" when missing)."""

    name: str
    type: str
    default: str
    unit: str
    doc: str


@dataclass(frozen=True)
class OptionDoc:
    """One CLI parameter of one command: the command path, its flags, and its help text."""

    command: str
    name: str
    kind: str
    default: str
    doc: str


def arg_docs(cls: type) -> dict[str, str]:
    """``{name: description}`` from the ``Args:`` section of a class's docstring."""
    lines = (cls.__doc__ or "").splitlines()
    docs: dict[str, str] = {}
    current = None
    in_args = False
    indent = 0
    for line in lines:
        stripped = line.strip()
        if stripped in {"Args:", "Attributes:"}:
            in_args, current, indent = True, None, len(line) - len(line.lstrip()) + 4
            continue
        if not in_args:
            continue
        if stripped and len(line) - len(line.lstrip()) < indent:
            in_args = False
            continue
        match = _ARG.match(stripped)
        if match and len(line) - len(line.lstrip()) == indent:
            current = match.group(1)
            docs[current] = match.group(2)
        elif current and stripped:
            docs[current] += " " + stripped
    return docs


def _is_stage(tp: object) -> bool:
    return isinstance(tp, type) and hasattr(tp, "SECTION") and dataclasses.is_dataclass(tp)


def _type_name(tp: object) -> str:
    text = tp.__name__ if isinstance(tp, type) else str(tp)
    text = re.sub(r"typing\.|annotated_types\.|pydantic\.types\.|collections\.abc\.", "", text)
    text = re.sub(r"Annotated\[(\w+), [^\]]*\]", r"\1", text)
    return text.replace("NoneType", "None")


def _default(field: dataclasses.Field) -> str:
    if field.default is not dataclasses.MISSING:
        return repr(field.default)
    if field.default_factory is not dataclasses.MISSING:  # type: ignore[misc]
        value = field.default_factory()  # type: ignore[misc]
        return "" if _is_stage(type(value)) else repr(value)
    return "required"


def _unit(name: str, doc: str) -> str:
    note = _UNIT_NOTE.search(doc)
    if note and not any(c in note.group(1) for c in "`,=:"):
        return note.group(1)
    return next((u for s, u in SUFFIX_UNITS.items() if name.endswith(s)), "")


def spec_fields(cls: type = ExperimentConfig, prefix: str = "") -> Iterator[FieldDoc]:
    """Every field of a stage and of the stages below it, depth first, in spec order."""
    hints = typing.get_type_hints(cls)
    docs = arg_docs(cls)
    for field in dataclasses.fields(cls):
        tp = hints[field.name]
        name = f"{prefix}{field.name}"
        doc = " ".join(docs.get(field.name, "").split())
        yield FieldDoc(name, _type_name(tp), _default(field), _unit(field.name, doc), doc)
        if _is_stage(tp):
            yield from spec_fields(tp, f"{name}.")


def cli_options(command: typing.Any = None, path: str = "testbed") -> Iterator[OptionDoc]:
    """Every command (its own help as the row without a name) and each of its parameters.

    ``command`` is a click command of typer's (typer carries its own click, so the tree is
    walked by what it has, not by click's classes)."""
    if command is None:
        from testbed.cli.main import app

        command = typer.main.get_command(app)
    yield OptionDoc(path, "", "command", "", (command.help or "").split("\n\n")[0].strip())
    if hasattr(command, "commands"):
        for name in sorted(command.commands):
            yield from cli_options(command.commands[name], f"{path} {name}")
        return
    for param in command.params:
        if param.name == "help":
            continue
        is_option = param.param_type_name == "option"
        flags = " / ".join(param.opts + list(param.secondary_opts)) if is_option else param.name
        default = "" if param.required or param.default is None else repr(param.default)
        doc = getattr(param, "help", None) or ""
        yield OptionDoc(path, flags, "option" if is_option else "argument", default, doc)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def spec_page() -> str:
    lines = [
        "# Experiment spec",
        "",
        "Every field of `testbed.experiments.spec.ExperimentConfig`, the one spec that `drive`,",
        "`compare`, `regress`, the studies, sweeps and the gym env read. In YAML, a dotted name",
        "is a nested key (`lidar.range_m: 6.0` is `lidar: {range_m: 6.0}`); a sweep varies",
        "fields by their dotted names. Generated from the code by `docs/gen_reference.py`.",
        "",
    ]
    section = None
    for f in spec_fields():
        top = f.name.split(".")[0] if "." in f.name else ""
        if top != section:
            section = top
            lines += ["", f"## `{top}`" if top else "## Top level", ""]
            lines += ["| field | type | default | unit | description |", "|---|---|---|---|---|"]
        lines.append(
            f"| `{f.name}` | `{_cell(f.type)}` | `{_cell(f.default)}` | {f.unit} | {_cell(f.doc)} |"
        )
    return "\n".join(lines) + "\n"


def cli_page() -> str:
    lines = [
        "# Command line",
        "",
        "Every `testbed` command and its options, generated from the typer app by",
        "`docs/gen_reference.py`. `testbed COMMAND --help` prints the same.",
    ]
    for o in cli_options():
        if o.kind == "command":
            lines += ["", f"## `{o.command}`", "", o.doc, ""]
            lines += ["| parameter | kind | default | description |", "|---|---|---|---|"]
        else:
            row = f"| `{_cell(o.name)}` | {o.kind} | `{_cell(o.default)}` | {_cell(o.doc)} |"
            lines.append(row)
    return "\n".join(lines) + "\n"


def main() -> None:
    import mkdocs_gen_files

    for name, page in (("reference/spec.md", spec_page()), ("reference/cli.md", cli_page())):
        with mkdocs_gen_files.open(name, "w") as out:
            out.write(page)


if __name__ in {"__main__", "<run_path>"}:
    main()
