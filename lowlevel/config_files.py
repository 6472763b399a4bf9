"""Loads a user's YAML file into a pydantic model and reports every mistake as `file:line:col: key: what`.

Used for world files and mission files. Before anything is parsed the input is bounded: only
regular files are read (a device, FIFO or directory is refused by what it is), at most
`MAX_FILE_BYTES`, as UTF-8 (or UTF-16/32 with a byte order mark), nested at most `MAX_DEPTH`
deep and holding at most `MAX_VALUES` values once aliases are expanded; so no file can hang the
loader or exhaust memory. YAML is read with the safe loader only (no tags, no code), duplicate
keys are errors, YAML 1.2 floats (`1e6`, `1.0e6`) are numbers, and all validation errors come
back in one pass, with huge values cut. It must not know the meaning of any file it loads: the
schemas live with their owners.
"""

from __future__ import annotations

import codecs
import os
import re
import reprlib
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeAlias, TypeVar

import pydantic
import yaml
from pydantic_core import ErrorDetails

from lowlevel.errors import UserError

M = TypeVar("M", bound=pydantic.BaseModel)
KeyPath = tuple[str | int, ...]

MAX_FILE_BYTES = 1 << 20  # 1 MiB: a mission or world is a few KB; anything this big is a mistake
MAX_DEPTH = 100  # nesting of mappings and sequences (a mission tree uses about three per tree level)
MAX_VALUES = 50_000  # after alias expansion: bounds every later pass (about 1 s of CPU at the limit)
MAX_LISTED_PROBLEMS = 50  # in the message; `ConfigError.problems` keeps them all
_SHORT_REPR = 80  # characters of a value echoed in a message before it is cut


@dataclass(frozen=True)
class Mark:
    line: int  # 1-based
    column: int  # 1-based


class ConfigError(UserError):
    """One or more mistakes in a config file; `problems` holds one line per mistake."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = problems
        noun = "problem" if len(problems) == 1 else "problems"
        listed = problems[:MAX_LISTED_PROBLEMS]
        if len(problems) > len(listed):
            listed = [*listed, f"... and {len(problems) - len(listed)} more"]
        super().__init__(f"{source}: {len(problems)} {noun}\n  " + "\n  ".join(listed))


def _cutting_repr() -> reprlib.Repr:
    r = reprlib.Repr()  # Python 3.11's Repr takes no settings in its constructor
    r.maxlevel, r.maxdict, r.maxlist, r.maxtuple, r.maxset = 2, 3, 3, 3, 3
    r.maxstring = r.maxlong = r.maxother = 40
    return r


_REPR = _cutting_repr()


class KeyProblems(ValueError):
    """Raised by a model validator for mistakes that involve several keys of the model.

    Each problem is (key path below the model, message); the loader reports each at its own key.
    """

    def __init__(self, problems: list[tuple[KeyPath, str]]):
        self.problems = problems
        super().__init__("; ".join(f"{'.'.join(str(k) for k in path)}: {message}" for path, message in problems))


def short_repr(value: Any) -> str:
    """`repr(value)`, or for a long one its beginning and how big it was."""
    full = repr(value)
    if len(full) <= _SHORT_REPR:
        return full
    if isinstance(value, str):
        size = f"a string of {len(value)} characters"
    elif isinstance(value, list):
        size = f"a list of {len(value)} items, {len(full)} characters as text"
    elif isinstance(value, dict):
        size = f"a mapping of {len(value)} keys, {len(full)} characters as text"
    else:
        size = f"{len(full)} characters as text"
    return f"{_REPR.repr(value)[:_SHORT_REPR]} ({size}, cut)"


def shorten_values(message: str, value: Any) -> str:
    """`message` with any whole `repr(value)` in it replaced by `short_repr(value)`."""
    full = repr(value)
    return message.replace(full, short_repr(value)) if len(full) > _SHORT_REPR else message


# YAML 1.2 core-schema floats: PyYAML follows YAML 1.1, where `1e6` and `1.0e6` are strings.
_YAML12_FLOAT = re.compile(r"^[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?$")
if TYPE_CHECKING:
    _BaseLoader: TypeAlias = yaml.SafeLoader  # the interface both loaders share
else:
    _BaseLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's parser when PyYAML has it


_MERGE_TAG = "tag:yaml.org,2002:merge"


class _MarkedLoader(_BaseLoader):
    """Safe loader that refuses duplicate keys (PyYAML silently keeps the last one)."""


def _construct_mapping(loader: _MarkedLoader, node: yaml.MappingNode, deep: bool = False) -> dict:
    seen: dict[Any, yaml.Node] = {}
    for key_node, _ in node.value:
        if key_node.tag == _MERGE_TAG:  # `<<: *defaults`; the constructor merges, explicit keys win
            continue
        key = loader.construct_object(key_node, deep=deep)
        try:
            first = seen.get(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "a key must be a plain value, not a list or mapping", key_node.start_mark
            ) from None
        if first is not None:
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"duplicate key {short_repr(key)} (first at line {first.start_mark.line + 1})",
                key_node.start_mark,
            )
        seen[key] = key_node
    return yaml.constructor.SafeConstructor.construct_mapping(loader, node, deep=deep)


_MarkedLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_MarkedLoader.add_implicit_resolver("tag:yaml.org,2002:float", _YAML12_FLOAT, list("-+.0123456789"))


_LIBYAML_TOO_DEEP = "exceeded maximum nesting depth"


class _TooBig(yaml.MarkedYAMLError):
    """A document over one of the loader's limits (depth, values after alias expansion)."""


def _check_limits(text: str) -> None:
    """Walk the parser's events once: refuse deep nesting, recursive aliases and alias bombs.

    Counts every value a consumer will see, an alias counting as the whole value it repeats,
    so the composer, the constructor and the validators after it all run on a bounded document.
    """
    open_sizes: list[int] = []  # values counted so far in each open collection
    open_anchors: list[str | None] = []
    sizes: dict[str, int] = {}  # anchor -> values in the anchored node, once it is closed
    total = 0
    for event in yaml.parse(text, Loader=_MarkedLoader):
        if isinstance(event, yaml.DocumentStartEvent) and total:
            raise yaml.composer.ComposerError(
                None, None, "more than one document (---) in the file; expected one", event.start_mark
            )
        if isinstance(event, (yaml.ScalarEvent, yaml.AliasEvent, yaml.CollectionStartEvent)):
            if isinstance(event, yaml.AliasEvent):
                if event.anchor in open_anchors:
                    raise _TooBig(
                        None, None, f"alias *{event.anchor} refers to a value that contains it", event.start_mark
                    )
                count = sizes.get(event.anchor, 1)
            else:
                count = 1
            total += count
            if total > MAX_VALUES:
                raise _TooBig(
                    None,
                    None,
                    f"the document holds more than {MAX_VALUES} values (counting each "
                    f"value an alias repeats); the limit is {MAX_VALUES}",
                    event.start_mark,
                )
            if isinstance(event, yaml.CollectionStartEvent):
                if len(open_sizes) >= MAX_DEPTH:
                    raise _TooBig(
                        None,
                        None,
                        f"nested more than {MAX_DEPTH} levels deep; the limit is {MAX_DEPTH}",
                        event.start_mark,
                    )
                open_sizes.append(0)
                open_anchors.append(event.anchor)
                continue
            if open_sizes:
                open_sizes[-1] += count
            if isinstance(event, yaml.ScalarEvent) and event.anchor is not None:
                sizes[event.anchor] = 1
        elif isinstance(event, yaml.CollectionEndEvent):
            size, anchor = open_sizes.pop() + 1, open_anchors.pop()
            if anchor is not None:
                sizes[anchor] = size
            if open_sizes:
                open_sizes[-1] += size


def _index_marks(node: yaml.Node, path: KeyPath, marks: dict[KeyPath, Mark], key_marks: dict[KeyPath, Mark]) -> None:
    marks[path] = Mark(node.start_mark.line + 1, node.start_mark.column + 1)
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = key_node.value
            if not isinstance(key, str):  # a list or mapping used as a key has no dotted path
                continue
            key_marks[path + (key,)] = Mark(key_node.start_mark.line + 1, key_node.start_mark.column + 1)
            _index_marks(value_node, path + (key,), marks, key_marks)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _index_marks(item, path + (i,), marks, key_marks)


@dataclass(frozen=True)
class LoadedYaml:
    """Parsed data plus where each value and key sits in the file.

    `root` is where `data` sits in the file: a part of a file (a mission's inline world) is
    checked as a document of its own while its errors still name the file's lines and full keys.
    """

    source: str
    data: Any
    marks: dict[KeyPath, Mark]
    key_marks: dict[KeyPath, Mark]
    root: KeyPath = ()

    def sub(self, path: KeyPath, data: Any) -> LoadedYaml:
        """The part of this document at `path` (holding `data`) as a document of its own."""
        return LoadedYaml(self.source, data, self.marks, self.key_marks, self.root + path)

    def has(self, path: KeyPath) -> bool:
        return self.root + path in self.marks

    def label(self, path: KeyPath) -> str:
        """The dotted key of `path` as the user sees it in the file."""
        parts = [_cut(str(p)) for p in self.root + path]
        if len(parts) > 12:  # a path from a deeply nested file: its two ends say where
            parts = [*parts[:6], f"...({len(parts) - 10} more)...", *parts[-4:]]
        return ".".join(parts) or "(top level)"

    def mark_of(self, path: KeyPath, *, key: bool = False) -> Mark:
        """The closest known position to `path` (the key itself when `key`, else its value)."""
        table = self.key_marks if key else self.marks
        full = self.root + tuple(path)
        for n in range(len(full), -1, -1):
            p = full[:n]
            if p in table:
                return table[p]
            if p in self.marks:
                return self.marks[p]
        return Mark(1, 1)

    def where(self, path: KeyPath, *, key: bool = False) -> str:
        m = self.mark_of(path, key=key)
        return f"{self.source}:{m.line}:{m.column}"


def _cut(text: str, limit: int = 40) -> str:
    return text if len(text) <= limit else f"{text[:limit]}...({len(text)} characters)"


def parse_yaml(text: str, source: str) -> LoadedYaml:
    """Parse YAML text safely and within the limits; every refusal is a ConfigError with its position."""
    if len(text) > MAX_FILE_BYTES:
        raise ConfigError(
            source,
            [f"{source}: {len(text)} characters, over the {_size(MAX_FILE_BYTES)} limit for mission and world files"],
        )
    try:
        _check_limits(text)
        loader = _MarkedLoader(text)
        try:
            node = loader.get_single_node()
            data = loader.construct_document(node) if node is not None else None
        finally:
            loader.dispose()
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark or err.context_mark
        where = f"{source}:{mark.line + 1}:{mark.column + 1}" if mark else source
        what, problem = ("too big", err.problem) if isinstance(err, _TooBig) else ("not valid YAML", err.problem)
        if problem == _LIBYAML_TOO_DEEP:  # libyaml's scanner can meet its own limit before our walk does
            what, problem = "too big", f"nested more than {MAX_DEPTH} levels deep; the limit is {MAX_DEPTH}"
        raise ConfigError(source, [f"{where}: {what}: {problem or err}"]) from None
    except yaml.YAMLError as err:
        raise ConfigError(source, [f"{source}: not valid YAML: {err}"]) from None
    marks: dict[KeyPath, Mark] = {}
    key_marks: dict[KeyPath, Mark] = {}
    if node is not None:
        _index_marks(node, (), marks, key_marks)
    return LoadedYaml(source, data, marks, key_marks)


def _size(n: int) -> str:
    return f"{n / (1 << 20):.1f} MiB" if n >= 1 << 20 else f"{n / 1024:.1f} KiB" if n >= 1024 else f"{n} bytes"


_FILE_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISFIFO, "a FIFO (named pipe)"),
    (stat.S_ISSOCK, "a socket"),
)
_BOMS = (
    (codecs.BOM_UTF32_LE, "utf-32"),
    (codecs.BOM_UTF32_BE, "utf-32"),
    (codecs.BOM_UTF8, "utf-8-sig"),
    (codecs.BOM_UTF16_LE, "utf-16"),
    (codecs.BOM_UTF16_BE, "utf-16"),
)


def _decode(raw: bytes, source: str) -> str:
    """The file's text: UTF-8, or UTF-8/16/32 marked by a byte order mark (as YAML allows)."""
    encoding = next((enc for bom, enc in _BOMS if raw.startswith(bom)), "utf-8")
    try:
        text = raw.decode(encoding)
    except UnicodeDecodeError as err:
        line = raw.count(b"\n", 0, err.start) + 1
        column = err.start - (raw.rfind(b"\n", 0, err.start) + 1) + 1
        raise ConfigError(
            source,
            [
                f"{source}:{line}:{column}: not {encoding.upper().replace('-SIG', '')} text "
                f"(byte 0x{raw[err.start]:02x}); a mission or world file is YAML saved as UTF-8"
            ],
        ) from None
    if "\x00" in text:
        line = text.count("\n", 0, text.index("\x00")) + 1
        raise ConfigError(
            source,
            [
                f"{source}:{line}: contains NUL characters: a binary file, or UTF-16/32 text "
                f"without a byte order mark; a mission or world file is YAML saved as UTF-8"
            ],
        )
    return text


def file_kind(mode: int) -> str | None:
    """What a file that is not a regular file is ("a directory", "a FIFO (named pipe)", ...), from
    its stat mode; None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    return next((name for test, name in _FILE_KINDS if test(mode)), "not a regular file")


def read_text(path: str | Path) -> str:
    """A mission or world file's text, refusing what is not a regular file or is over the size limit."""
    p = Path(path)
    try:
        info = os.stat(p)  # stat, not open: opening a FIFO would block until a writer came
        kind = file_kind(info.st_mode)
        if kind is not None:
            raise ConfigError(str(p), [f"{p}: is {kind}, not a mission or world file"])
        if info.st_size > MAX_FILE_BYTES:
            raise ConfigError(
                str(p),
                [f"{p}: {_size(info.st_size)}, over the {_size(MAX_FILE_BYTES)} limit for mission and world files"],
            )
        with open(p, "rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(str(p), [f"{p}: no such file"]) from None
    except OSError as err:
        raise ConfigError(str(p), [f"{p}: cannot read: {err.strerror or err}"]) from None
    except ValueError as err:  # a path the system cannot hold (a NUL character)
        raise ConfigError(repr(str(p)), [f"{str(p)!r}: cannot read: {err}"]) from None
    if len(raw) > MAX_FILE_BYTES:  # a file that grew, or one whose size stat does not know (/proc)
        raise ConfigError(str(p), [f"{p}: over the {_size(MAX_FILE_BYTES)} limit for mission and world files"])
    return _decode(raw, str(p))


def read_yaml(path: str | Path) -> LoadedYaml:
    """Read and parse a YAML file; unreadable, oversized or non-text files become a ConfigError naming the path."""
    return parse_yaml(read_text(path), str(Path(path)))


def _expected(err: ErrorDetails) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "required key is missing"
    if kind == "literal_error":
        return f"expected one of {ctx.get('expected', '')}"
    if kind == "value_error" and "error" in ctx:
        return str(ctx["error"])
    if kind == "finite_number":
        return "expected a finite number (not nan or inf)"
    if kind == "union_tag_invalid":
        tag = err["input"].get(ctx["discriminator"].strip("'")) if isinstance(err["input"], dict) else ctx["tag"]
        return f"expected one of {ctx['expected_tags']} (got {short_repr(tag)})"
    text = shorten_values(err["msg"][0].lower() + err["msg"][1:], err.get("input"))
    return text if len(text) <= 4 * _SHORT_REPR else f"{text[: 4 * _SHORT_REPR]}... ({len(text)} characters, cut)"


def _file_path(doc: LoadedYaml, loc: KeyPath) -> KeyPath:
    """`loc` without the parts pydantic adds that are not keys in the file (union tags, validators)."""
    path: KeyPath = ()
    for i, part in enumerate(loc):
        candidate = path + (part,)
        if doc.has(candidate) or i == len(loc) - 1:
            path = candidate
    return path


def format_validation_error(
    doc: LoadedYaml, error: pydantic.ValidationError, known: dict[KeyPath, list[str]] | None = None
) -> list[str]:
    """One `file:line:col: key: problem (got ...)` line per pydantic error."""
    problems = []
    for err in error.errors(include_url=False):
        loc = _file_path(doc, tuple(err["loc"]))
        raised = (err.get("ctx") or {}).get("error")
        if err["type"] == "value_error" and isinstance(raised, KeyProblems):
            for sub, message in raised.problems:
                problems.append(f"{doc.where(loc + sub)}: {doc.label(loc + sub)}: {message}")
            continue
        if err["type"] == "union_tag_invalid" and doc.has(loc + (err["ctx"]["discriminator"].strip("'"),)):
            loc = loc + (err["ctx"]["discriminator"].strip("'"),)  # the tag's own key, not the whole item
        is_key_problem = err["type"] == "extra_forbidden"
        line = f"{doc.where(loc, key=is_key_problem)}: {doc.label(loc)}: {_expected(err)}"
        if err["type"] not in ("missing", "extra_forbidden", "value_error", "union_tag_invalid"):
            line += f" (got {short_repr(err['input'])})"
        elif is_key_problem and known is not None:
            allowed = known.get(tuple(p for p in loc[:-1] if not isinstance(p, int)))
            if allowed:
                line += f"; expected one of: {', '.join(allowed)}"
        problems.append(line)
    return problems


def validate(doc: LoadedYaml, model: type[M], known: dict[KeyPath, list[str]] | None = None) -> M:
    """Validate parsed YAML against `model`; every problem is reported at once in a ConfigError."""
    if doc.data is None:
        what = "the file is empty" if not doc.root else "expected a mapping of keys, got nothing"
        raise ConfigError(doc.source, [f"{doc.where(())}: {what}" if doc.root else f"{doc.source}:1:1: {what}"])
    if not isinstance(doc.data, dict):
        raise ConfigError(
            doc.source, [f"{doc.where(())}: {doc.label(())}: expected a mapping of keys, got {short_repr(doc.data)}"]
        )
    try:
        return model.model_validate(doc.data)
    except pydantic.ValidationError as err:
        raise ConfigError(doc.source, format_validation_error(doc, err, known)) from None
