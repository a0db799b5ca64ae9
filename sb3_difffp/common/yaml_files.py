"""
YAML documents a user gives (a config, a results folder's ``config.yml``, a ``KEY:VALUE`` of the command line), read
so that a hostile one cannot turn into a hang, a memory blow-up or a traceback: at most :data:`~sb3_difffp.common.io.
MAX_YAML_BYTES`, nested at most :data:`~sb3_difffp.common.io.MAX_DEPTH` levels, no aliases (whose expansion turns a
few hundred bytes into billions of items) and no repeated key; every refusal one line naming the document.
"""

import functools
import os
from collections.abc import Hashable
from typing import Any

import yaml

from sb3_difffp.common.io import MAX_DEPTH, MAX_YAML_BYTES, DamagedFileError, decode_text, one_line, quote, read_bounded


def _alias_refused(where: Any, mark: Any) -> DamagedFileError:
    return DamagedFileError(f"{where} uses a YAML alias (line {mark.line + 1}): aliases are not accepted here.")


def _too_deep(where: Any) -> DamagedFileError:
    return DamagedFileError(f"{where} nests more than {MAX_DEPTH} levels deep, more than a YAML file may here.")


@functools.cache
def _yaml_loaders() -> tuple[Any, Any]:
    """
    The loaders of :func:`parse_yaml`: the one that composes the document (libyaml's where PyYAML has it, else
    PyYAML's own, which checks aliases and depth as it composes), and libyaml's event parser for the checks before
    libyaml composes (None without libyaml).
    """

    class UniqueKeys:
        """A constructor that refuses a key given twice in one mapping (PyYAML keeps the last, silently)."""

        where: Any = None

        def construct_mapping(self, node: Any, deep: bool = False) -> Any:
            if isinstance(node, yaml.MappingNode):
                seen: set[Any] = set()
                for key_node, _ in node.value:
                    if key_node.tag == "tag:yaml.org,2002:merge":  # "<<": merged keys may be overridden
                        continue
                    key = self.construct_object(key_node, deep=deep)  # type: ignore[attr-defined]
                    if isinstance(key, Hashable):  # else PyYAML refuses it below
                        if key in seen:
                            raise DamagedFileError(
                                f"{self.where} repeats the key {quote(key)} (line {key_node.start_mark.line + 1}): a key "
                                "may appear once in a mapping."
                            )
                        seen.add(key)
            return super().construct_mapping(node, deep)  # type: ignore[misc]

    class PythonLoader(UniqueKeys, yaml.SafeLoader):
        depth = 0

        def compose_node(self, parent: Any, index: Any) -> Any:
            if self.check_event(yaml.AliasEvent):
                raise _alias_refused(self.where, self.peek_event().start_mark)
            self.depth += 1
            try:
                if self.depth > MAX_DEPTH:
                    raise _too_deep(self.where)
                return super().compose_node(parent, index)
            finally:
                self.depth -= 1

    if not getattr(yaml, "__with_libyaml__", False):
        return PythonLoader, None

    class CLoader(UniqueKeys, yaml.CSafeLoader):  # type: ignore[misc, name-defined]
        pass

    return CLoader, yaml.CSafeLoader  # type: ignore[attr-defined]


def _check_yaml_events(events: Any, text: str, where: Any) -> None:
    """Refuse an alias, or nesting deeper than :data:`MAX_DEPTH`, in one pass over libyaml's events."""

    parser = events(text)
    depth = 0  # of the open collections; a scalar lies one deeper, as the composer counts nodes
    try:
        while parser.check_event():
            event = parser.get_event()
            if isinstance(event, yaml.AliasEvent):
                raise _alias_refused(where, event.start_mark)
            if isinstance(event, yaml.CollectionStartEvent):
                depth += 1
                if depth > MAX_DEPTH:
                    raise _too_deep(where)
            elif isinstance(event, yaml.CollectionEndEvent):
                depth -= 1
            elif isinstance(event, yaml.ScalarEvent) and depth >= MAX_DEPTH:
                raise _too_deep(where)
    finally:
        parser.dispose()


def parse_yaml(text: str, where: Any) -> Any:
    """
    The YAML document ``text``, read from ``where`` (for messages), as PyYAML's ``safe_load`` gives it, but bounded:
    at most :data:`MAX_YAML_BYTES` and :data:`MAX_DEPTH` levels, no aliases (``*name``), whose expansion turns a small
    file into an unbounded value, and no key given twice in a mapping. With libyaml (PyYAML's wheels bundle it) the
    checks are one pass over its events before it composes the document, and reading takes well under a second at
    the limit; PyYAML's own parser checks as it composes (a few times slower). Its nodes, with their positions in the
    text, and the values made take at most about 300 times the text's size (20 MB at the limit).

    :raises DamagedFileError: naming ``where`` if it is too large, not UTF-8 (a lone surrogate), nested too deeply,
        uses an alias, repeats a key, or holds a value Python cannot make (an integer of more than 4300 digits, a date
        that does not exist)
    :raises yaml.YAMLError: if it is not YAML
    """
    if len(text) > MAX_YAML_BYTES:
        raise DamagedFileError(f"{where} holds {len(text)} characters, more than the {MAX_YAML_BYTES} a YAML file may here.")
    try:  # a lone surrogate (a command line's undecodable byte, as Python passes it on) is no character of a text
        text.encode("utf-8")
    except UnicodeEncodeError as error:
        raise DamagedFileError(
            f"{where} is not UTF-8 text (a byte that is no character, at character {error.start}): YAML is read as UTF-8."
        ) from None
    loader_class, events = _yaml_loaders()
    if events is not None:
        _check_yaml_events(events, text, where)
    loader = loader_class(text)
    loader.where = where
    try:
        return loader.get_single_data()
    except DamagedFileError:
        raise
    # PyYAML's int(), float() and date() of a scalar, and its constructors of a tag on a scalar they do not match
    # (!!timestamp on a word: an AttributeError).
    except (ValueError, TypeError, OverflowError, AttributeError, IndexError, KeyError) as error:
        raise DamagedFileError(f"{where} holds a value that cannot be read ({quote(one_line(error))}).") from error
    except MemoryError:
        raise DamagedFileError(f"{where} holds more values than memory holds.") from None
    finally:
        loader.dispose()


def read_yaml(path: str | os.PathLike, where: Any = None) -> Any:
    """
    The YAML document in ``path`` (:func:`read_bounded`, at most :data:`MAX_YAML_BYTES`), decoded as UTF-8 and parsed
    by :func:`parse_yaml`; ``where`` names it in messages (``path`` by default).

    :raises FileNotFoundError: if ``path`` does not exist
    :raises DamagedFileError: naming the file if it is not a regular file, too large, not UTF-8, or refused by
        :func:`parse_yaml`
    :raises yaml.YAMLError: if it is not YAML
    """
    where = path if where is None else where
    text = decode_text(read_bounded(path, MAX_YAML_BYTES, "a YAML file"), where, "a YAML file")
    return parse_yaml(text, where)
