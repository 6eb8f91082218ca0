"""The stand-in's answers to Code as Policies' LMPs (`capbench.policy.strategies.cap`).

tabletop_ui answers with the task suite's program, less the parts CaP would ask a sub-LMP
for: those become calls (`block_name = parse_obj_name('the block closest to the blue
bowl', ...)`), and the sub-LMP answers its query with the program lines it replaces (or a
few-shot example whose query it sees again), so that it computes from the scene through
the API; fgen copies the examples' functions. The per-template `DELEGATIONS` say which
parts are delegated; `tests/standin/test_scripted.py` checks they cover every template.
"""

from __future__ import annotations

import ast
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from itertools import product
from string import Formatter

from capbench.isolation.modeltext import ModelTextError, parse_python
from capbench.llm.base import CallKey, LLMRequest
from capbench.policy.strategies.cap import NESTED_LMPS
from capbench.standin.programs import match_wording, unknown_instruction
from capbench.standin.reading import Answer, conversation, last_query, last_user
from capbench.tasks import get_template
from capbench.tasks.base import SLOT_VALUES

_DEFINE = re.compile(r"^# define function: (.+?)\.?\s*$", re.MULTILINE)


def _example_code(prompt: str, query_line: str) -> str | None:
    """The code a few-shot example gives for exactly this query line, if one does."""
    lines = prompt.splitlines()
    for i, line in enumerate(lines):
        if line.strip() == query_line:
            body = []
            for follow in lines[i + 1:]:
                if follow.startswith(("# ", "objects = [")) or not follow.strip():
                    break
                body.append(follow)
            return "\n".join(body) + "\n" if body else None
    return None

Selector = Callable[[list[ast.stmt]], ast.expr]


def _named(name: str) -> Selector:
    """The program's variable `name`."""
    return lambda body: ast.Name(name, ast.Load())


def _put_argument(index: int) -> Selector:
    """What (0) or where to (1) the program's last top-level `put_first_on_second` moves."""
    def select(body: list[ast.stmt]) -> ast.expr:
        calls = [s.value for s in body if isinstance(s, ast.Expr)
                 and isinstance(s.value, ast.Call) and isinstance(s.value.func, ast.Name)
                 and s.value.func.id == "put_first_on_second"]
        return calls[-1].args[index]
    return select


@dataclass(frozen=True)
class Delegation:
    """A part of a template's program that tabletop_ui asks the sub-LMP `lmp` for.

    `query` words it, with slots named by their kind ("the block {distance} to the {bowl}");
    `result` picks the program's expression that the sub-LMP's `ret_val` stands for;
    `var` is the variable the top-level code keeps the answer in.
    """

    lmp: str
    query: str
    result: Selector
    var: str

    def attributes(self, query: str) -> dict[str, str] | None:
        """The slot values that word this delegation's query as `query`, if any do."""
        slots = [slot for _, slot, _, _ in Formatter().parse(self.query) if slot]
        for values in product(*(SLOT_VALUES[slot] for slot in slots)):
            attributes = dict(zip(slots, values, strict=True))
            if self.query.format(**attributes) == query.lower():
                return attributes
        return None

    def call(self, attributes: Mapping[str, str]) -> str:
        """The top-level statement that asks the sub-LMP, as CaP's few-shot examples do."""
        scene = ", f'objects = {get_obj_names()}'" if NESTED_LMPS[self.lmp][0] else ""
        return f"{self.var} = {self.lmp}({self.query.format(**attributes)!r}{scene})"


def _moved(query: str) -> Delegation:
    return Delegation("parse_obj_name", query, _put_argument(0), "block_name")


_BLOCKS = Delegation("parse_obj_name", "the blocks", _named("block_names"), "block_names")
_PLACE = Delegation("parse_position", "the {place}", _put_argument(1), "place_pos")
# Per template, in the order they are taken out of its program.
DELEGATIONS: dict[str, tuple[Delegation, ...]] = {
    "pick_place": (_moved("the {block}"),
                   Delegation("parse_obj_name", "the {target}", _put_argument(1), "target_name")),
    "stack_all": (_BLOCKS,),
    "all_on_location": (_BLOCKS, _PLACE),
    "all_in_bowl": (_BLOCKS,),
    "matching_bowls": (_BLOCKS,),
    "block_direction_of_bowl": (_moved("the block to the {direction} of the {bowl}"), _PLACE),
    "block_distance_to_bowl": (_moved("the block {distance} to the {bowl}"), _PLACE),
    "nth_block_from_direction": (_moved("the {nth} block from the {direction}"), _PLACE),
    "different_corners": (_BLOCKS,),
    "mismatched_bowls": (_BLOCKS,),
    "stack_on_location": (_BLOCKS, _PLACE),
    "magnitude_direction_of_bowl": (Delegation(
        "parse_position", "a point {magnitude} to the {direction} of the {bowl}",
        _put_argument(1), "target_pos"),),
    "corner_distance_to_bowl": (Delegation(
        "parse_position", "the corner {distance} to the {bowl}", _put_argument(1), "corner_pos"),),
    "line": (_BLOCKS,),
}


class _AnyOther(dict[str, str]):
    """A delegation's slot values, and any valid value for its template's other slots
    (named by kind, as every template's are): the lines the delegation covers never read
    those."""

    def __missing__(self, slot: str) -> str:
        return SLOT_VALUES[slot][0]


def _loads(node: ast.AST) -> set[str]:
    return {n.id for n in ast.walk(node) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)}


def _stores(stmt: ast.stmt) -> set[str]:
    if not isinstance(stmt, ast.Assign):
        return set()
    return {n.id for t in stmt.targets for n in ast.walk(t) if isinstance(n, ast.Name)}


def _definitions(body: list[ast.stmt], names: set[str]) -> set[int]:
    """Indices of the top-level assignments that `names` depend on, transitively."""
    wanted, found = set(names), set()
    for i in reversed(range(len(body))):
        if _stores(body[i]) & wanted:
            found.add(i)
            wanted |= _loads(body[i])
    return found


class _Substitute(ast.NodeTransformer):
    """Replaces every occurrence of one expression by a variable."""

    def __init__(self, expression: ast.expr, var: str) -> None:
        self.dumped, self.var = ast.dump(expression), var

    def visit(self, node: ast.AST) -> ast.AST:
        if isinstance(node, ast.expr) and ast.dump(node) == self.dumped:
            return ast.Name(self.var, ast.Load())
        return super().visit(node)


def delegated_program(program: str, delegation: Delegation, attributes: Mapping[str, str]) -> str:
    """`program` asking `delegation`'s sub-LMP at run time for the part it covers.

    The call takes the place of the first statement it replaces, or else comes right
    before the first statement that reads it.
    """
    body = ast.parse(program).body
    result = delegation.result(body)
    covered = _definitions(body, _loads(result))
    rest = {i: _Substitute(result, delegation.var).visit(stmt)
            for i, stmt in enumerate(body) if i not in covered}
    at = min(covered | {i for i, stmt in rest.items() if delegation.var in _loads(stmt)})
    lines = [ast.unparse(stmt) for i, stmt in rest.items() if i < at]
    lines += [delegation.call(attributes)]
    lines += [ast.unparse(stmt) for i, stmt in rest.items() if i >= at]
    return "\n".join(lines) + "\n"


def sub_lmp_code(program: str, delegation: Delegation) -> str:
    """A sub-LMP's answer: the lines of `program` that compute `delegation`'s result."""
    body = ast.parse(program).body
    result = delegation.result(body)
    covered = [body[i] for i in sorted(_definitions(body, _loads(result)))]
    last = covered[-1] if covered else None
    if (isinstance(result, ast.Name) and isinstance(last, ast.Assign)
            and _stores(last) == {result.id}):
        covered, result = covered[:-1], last.value
    return "".join(f"{ast.unparse(stmt)}\n" for stmt in covered) + \
        f"ret_val = {ast.unparse(result)}\n"


def cap_program(instruction: str) -> str:
    """tabletop_ui's answer: the task suite's program, its look-ups asked of sub-LMPs."""
    match = match_wording(instruction)
    if match is None:
        return unknown_instruction(instruction)
    template, attributes = match
    code = template.program(attributes)
    for delegation in DELEGATIONS.get(template.id, ()):
        code = delegated_program(code, delegation, attributes)
    return code


def _delegated_answer(lmp: str, query: str) -> str | None:
    """The code for a query tabletop_ui's own programs ask `lmp`, computed from the scene."""
    for template_id, delegations in DELEGATIONS.items():
        for delegation in delegations:
            attributes = delegation.attributes(query) if delegation.lmp == lmp else None
            if attributes is not None:
                program = get_template(template_id).program(_AnyOther(attributes))
                return sub_lmp_code(program, delegation)
    return None


# What a sub-LMP answers a query it cannot resolve: its return value unchanged or unknown.
_UNRESOLVED = {"transform_shape_pts": "new_shape_pts = shape_pts\n"}


def answer(part: str, request: LLMRequest) -> str:
    """The code LMP `part` answers `request` with, whichever few-shot form it was sent in."""
    prompt, script = last_user(request), conversation(request)
    if part == "tabletop_ui":
        return cap_program(last_query(prompt))
    if part == "fgen":
        signatures = _DEFINE.findall(prompt)
        return _fgen(script, signatures[-1] if signatures else "")
    query = last_query(prompt)
    code = _example_code(script.rsplit("\n", 1)[0], f"# {query}.")
    return (code or _delegated_answer(part, query)
            or _UNRESOLVED.get(part, "ret_val = None\n"))


# From a word's start only: `(\w+)\s*\(` alone retries from every character of a long
# word, quadratic in a long call site.
_CALLED = re.compile(r"\b(\w+)\s*\(")


def defined_name(signature: str) -> str:
    """The function a fgen call site asks for: `f(...)`, `x = f(...)` or `a, b = f(k=v)`.

    Read with `ast`, since keyword arguments put `=` inside the call; a site that does
    not parse falls back to the first name before a `(`.
    """
    try:
        body = parse_python(signature.strip()).body
    except ModelTextError:
        body = []
    value = body[0].value if body and isinstance(body[0], (ast.Assign, ast.Expr)) else None
    if isinstance(value, ast.Call) and isinstance(value.func, ast.Name):
        return value.func.id
    found = _CALLED.search(signature)
    return found.group(1) if found else signature.strip()


def _fgen(prompt: str, signature: str) -> str:
    name = defined_name(signature)
    defs = re.findall(rf"^def {re.escape(name)}\(.*?(?=^\S|\Z)", prompt, re.MULTILINE | re.S)
    if defs:
        return defs[0].rstrip() + "\n"
    return (f"def {name}(*args, **kwargs):\n"
            f"    raise NotImplementedError('the scripted model cannot write {name}()')\n")


def respond(part: str, request: LLMRequest, key: CallKey, *, tool_calls: bool) -> Answer:
    """The stand-in answerer `cap` registers (`capbench.standin.Answerer`): code, no tools."""
    return answer(part, request), []
