"""YAML text to Python values, safely: for job files, keys files and ``--set`` values.

PyYAML's SafeLoader refuses arbitrary objects but not everything hostile; this loader also refuses,
each as one :class:`~farmcoat.errors.FarmcoatError` line with the place in the text:

- a key given twice in one mapping (PyYAML silently keeps the last);
- alias bombs ("billion laughs"): aliases may repeat at most :data:`MAX_ALIAS_VALUES` values in
  all (an alias counts every value under its anchor), and an alias may not sit inside its own
  anchor; so the values, the line table and validation are bounded by the text's size;
- nesting deeper than :data:`MAX_DEPTH` (a job is nested about 8 deep; 100,000 brackets would
  otherwise exhaust Python's recursion limit), counted through aliases too;
- characters YAML does not allow (a NUL byte, other control characters), with their line;
- scalars Python cannot hold (an integer of more than 4,300 digits, a bad ``!!int``).
"""

from __future__ import annotations

import yaml

from ..errors import FarmcoatError

#: The most values that aliases may repeat in one document, all aliases together.
MAX_ALIAS_VALUES = 10_000
#: The deepest nesting of mappings and lists (through aliases too).
MAX_DEPTH = 64


class SafeLineLoader(yaml.SafeLoader):
    """A SafeLoader with the limits of this module's docstring."""

    def __init__(self, stream):
        super().__init__(stream)
        self._depth = 0
        self._repeated = 0
        self._sizes: dict[int, tuple[int, int]] = {}  # id(node) -> (values under it, depth), once composed

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            node = self.anchors.get(event.anchor)
            if node is not None:
                if id(node) not in self._sizes:
                    raise yaml.composer.ComposerError(
                        None,
                        None,
                        f"alias *{event.anchor} is used inside its own anchor &{event.anchor}",
                        event.start_mark,
                    )
                size, depth = self._sizes[id(node)]
                self._repeated += size
                if self._repeated > MAX_ALIAS_VALUES:
                    raise yaml.composer.ComposerError(
                        None,
                        None,
                        f"aliases repeat more than {MAX_ALIAS_VALUES} values (an alias bomb?): "
                        "write the values out or use fewer aliases",
                        event.start_mark,
                    )
                if self._depth + depth > MAX_DEPTH:
                    raise yaml.composer.ComposerError(
                        None, None, f"alias *{event.anchor} nests values more than {MAX_DEPTH} deep", event.start_mark
                    )
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise yaml.composer.ComposerError(
                None, None, f"nested more than {MAX_DEPTH} deep", self.peek_event().start_mark
            )
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        if isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        elif isinstance(node, yaml.SequenceNode):
            children = node.value
        else:
            children = ()
        known = [self._sizes.get(id(c), (1, 1)) for c in children]
        self._sizes[id(node)] = (1 + sum(s for s, _ in known), 1 + max((d for _, d in known), default=0))
        return node

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            if isinstance(key_node, yaml.ScalarNode) and key_node.tag != "tag:yaml.org,2002:merge":
                key = key_node.value
                if key in seen:
                    problem = f"duplicate key '{key}' (first given on line {seen[key]})"
                    raise yaml.constructor.ConstructorError(None, None, problem, key_node.start_mark)
                seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep)

    def construct_object(self, node, deep=False):
        try:
            return super().construct_object(node, deep)
        except yaml.YAMLError:
            raise
        except (ValueError, TypeError, OverflowError, ArithmeticError, LookupError) as exc:
            reason = " ".join(str(exc).split()) or type(exc).__name__
            if "Exceeds the limit" in reason:  # Python's int() refuses more than 4300 digits
                reason = "a number of more than 4300 digits"
            problem = f"cannot read the value {_brief(node)} ({reason})"
            raise yaml.constructor.ConstructorError(None, None, problem, node.start_mark) from None


def _brief(node) -> str:
    text = node.value if isinstance(node, yaml.ScalarNode) else node.tag
    text = repr(text)
    return text if len(text) <= 40 else text[:37] + "..."


def _reader_problem(exc: yaml.reader.ReaderError, text: str, shown: str) -> FarmcoatError:
    position = exc.position if isinstance(exc.position, int) else 0
    before = text[:position]
    line, column = before.count("\n") + 1, position - (before.rfind("\n") + 1) + 1
    char = exc.character
    code = f"#x{ord(char):04x}" if isinstance(char, str) else f"#x{char:02x}" if isinstance(char, int) else "?"
    return FarmcoatError(
        f"{shown}:{line}:{column}: bad YAML: unacceptable character {code} "
        "(control characters and NUL bytes are not allowed)"
    )


def parse_yaml(text: str, shown: str):
    """``(data, node)``: the document in ``text`` and its node tree (None for an empty document).

    Raises one-line :class:`FarmcoatError` ``shown:LINE:COLUMN: bad YAML: ...``."""
    try:
        loader = SafeLineLoader(text)
    except yaml.reader.ReaderError as exc:
        raise _reader_problem(exc, text, shown) from None
    try:
        node = loader.get_single_node()
        data = loader.construct_document(node) if node is not None else None
    except yaml.reader.ReaderError as exc:
        raise _reader_problem(exc, text, shown) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f"{shown}:{mark.line + 1}:{mark.column + 1}" if mark else shown
        context = f" ({exc.context})" if exc.context and exc.problem else ""
        raise FarmcoatError(f"{where}: bad YAML: {exc.problem or exc.context}{context}") from None
    except yaml.YAMLError as exc:
        raise FarmcoatError(f"{shown}: bad YAML: {exc}") from None
    except RecursionError:  # a last resort: the depth limit above should come first
        raise FarmcoatError(f"{shown}: bad YAML: nested too deep") from None
    finally:
        loader.dispose()
    return data, node
