"""The scripted backend: a deterministic stand-in model for tests, demos and cassettes.

It is not a language model and says so: every answer's `model` is
"scripted/<strategy>" and costs 0.0 USD. It recognises the prompt it answers from the
`Role: <strategy>/<part>` line that starts every capbench system message, reads the
instruction and the scene's object names from the prompt (never the episode's goal),
and answers as a capable model would, from the task suite's `match_instruction` +
`program`: CaP's tabletop_ui gets that program with its object look-ups and positions
asked of parse_obj_name / parse_position at run time, as CaP's few-shot examples do, and
those sub-LMPs answer the queries it asks with the program lines the calls replaced
(or a few-shot example whose query they see again), so they compute from the scene
through the API; fgen copies the examples' functions. CoT gets reasoning followed by the
program, and the multi-agent chain its tool calls (or, without tools, their JSON
arguments). Token counts are estimates (4 characters a token).
"""

from __future__ import annotations

import ast
import json
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from itertools import product
from string import Formatter
from typing import Any

from capbench.llm.base import CallKey, LLMRequest, LLMResponse, ToolCall, Usage
from capbench.policy.cap import NESTED_LMPS
from capbench.tasks import Template, get_template, match_instruction
from capbench.tasks.base import SLOT_VALUES
from capbench.tasks.vocab import PLACE_NORMALIZED

_ROLE = re.compile(r"^Role: (\w+)/(\w+)", re.MULTILINE)
_OBJECTS = re.compile(r"^objects = (\[.*\])\s*$", re.MULTILINE)
_QUERY = re.compile(r"^# (.+?)\.?\s*$", re.MULTILINE)
_DEFINE = re.compile(r"^# define function: (.+?)\.?\s*$", re.MULTILINE)
_CONTEXT_LINE = {"command": re.compile(r"^Command: (.*)$", re.MULTILINE),
                 "objects": re.compile(r"^Scene objects: (.*)$", re.MULTILINE)}
_PLACES = {**PLACE_NORMALIZED, "middle": (0.5, 0.5)}

Answer = tuple[str | None, list[ToolCall]]


def _text(message: dict[str, Any]) -> str:
    content = message.get("content")
    return content if isinstance(content, str) else ""


def _last_user(request: LLMRequest) -> str:
    users = [_text(m) for m in request.messages if m.get("role") == "user"]
    return users[-1] if users else ""


def _objects(text: str) -> list[str]:
    found = _OBJECTS.findall(text)
    if not found:
        return []
    try:
        names = ast.literal_eval(found[-1])
    except (ValueError, SyntaxError):
        return []
    return [str(n) for n in names]


def _last_query(text: str) -> str:
    queries = _QUERY.findall(text)
    return queries[-1].strip() if queries else ""


# Everyday wordings of a suite instruction (as typed into `capbench try`), and the suite's.
_REWORDINGS = ((re.compile(r"(?:put|place|move) the (\w+ block) (?:on top of|onto|on|into|in) "
                           r"the (\w+ (?:block|bowl))\s*\.?", re.IGNORECASE),
                "Pick up the {} and place it on the {}"),)


def _match(instruction: str) -> tuple[Template, dict[str, str]] | None:
    """The template an instruction is worded after, also in an everyday wording of it."""
    for pattern, suite_words in _REWORDINGS:
        found = pattern.fullmatch(instruction.strip())
        if found:
            instruction = suite_words.format(*found.groups())
    return match_instruction(instruction)


def program_for(instruction: str) -> str | None:
    """The task suite's program for an instruction in one of its templates' words."""
    match = _match(instruction)
    return None if match is None else match[0].program(match[1])


def _unknown_instruction(instruction: str) -> str:
    return f"say({'the scripted model knows no task worded like: ' + instruction!r})\n"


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


def mentioned(command: str, objects: list[str]) -> list[str]:
    """The scene objects a command names, or all of a kind for "the blocks"/"the bowls"."""
    text = command.lower()
    names = [name for name in objects if name in text]
    for kind in ("block", "bowl"):
        if f"{kind}s" in text:
            names += [n for n in objects if n.endswith(kind) and n not in names]
    return names


def object_expressions(command: str, objects: list[str]) -> dict[str, str]:
    """The ObjectParser's record: each named object, and "the blocks"/"the bowls" groups."""
    text = command.lower()
    found = {name: repr(name) for name in objects if name in text}
    for kind in ("block", "bowl"):
        if f"{kind}s" in text:
            found[f"the {kind}s"] = f"[name for name in get_obj_names() if {kind!r} in name]"
    return found


def named_places(command: str) -> dict[str, str]:
    """Each named place a command mentions, as a `denormalize_xy` expression."""
    text = command.lower()
    return {place: f"denormalize_xy([{u}, {v}])" for place, (u, v) in _PLACES.items()
            if place in text}


# ---- Code as Policies' LMPs ----------------------------------------------------------
# tabletop_ui answers with the task suite's program, less the parts CaP would ask a sub-LMP
# for: those become calls (`block_name = parse_obj_name('the block closest to the blue
# bowl', ...)`), and the sub-LMP answers its query with the program lines it replaces.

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
    match = _match(instruction)
    if match is None:
        return _unknown_instruction(instruction)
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


def _cap(role: str, request: LLMRequest) -> Answer:
    prompt = _last_user(request)
    if role == "tabletop_ui":
        return cap_program(_last_query(prompt)), []
    if role == "fgen":
        signatures = _DEFINE.findall(prompt)
        return _fgen(prompt, signatures[-1] if signatures else ""), []
    query = _last_query(prompt)
    code = _example_code(prompt.rsplit("\n", 1)[0], f"# {query}.")
    return (code or _delegated_answer(role, query)
            or _UNRESOLVED.get(role, "ret_val = None\n")), []


def _fgen(prompt: str, signature: str) -> str:
    name = re.sub(r"^.*?=\s*", "", signature).split("(")[0].strip()
    defs = re.findall(rf"^def {re.escape(name)}\(.*?(?=^\S|\Z)", prompt, re.MULTILINE | re.S)
    if defs:
        return defs[0].rstrip() + "\n"
    return (f"def {name}(*args, **kwargs):\n"
            f"    raise NotImplementedError('the scripted model cannot write {name}()')\n")


# ---- chain of thought -----------------------------------------------------------------

def _cot(role: str, request: LLMRequest) -> Answer:
    prompt = _last_user(request)
    instruction, objects = _last_query(prompt), _objects(prompt)
    match = _match(instruction)
    if match is None:
        fallback = _unknown_instruction(instruction)
        return f"Reasoning:\nPlan: none.\nCode:\n```python\n{fallback}```\n", []
    template, attributes = match
    reasoning = (
        "Reasoning:\n"
        f"Objects: the command involves {mentioned(instruction, objects) or 'no named object'}"
        f"; the table holds {objects}.\n"
        f"Relations: it reads as the task '{template.id}' with {dict(attributes)}.\n"
        "Plan: carry out that task's program through the robot API.\n"
    )
    return f"{reasoning}Code:\n```python\n{template.program(attributes)}```\n", []


# ---- the multi-agent chain ------------------------------------------------------------

def _chain_arguments(agent: str, command: str, objects: list[str]) -> list[tuple[str, dict]]:
    """The calls each agent makes, in order: its record, then its handoff."""
    calls: dict[str, list[tuple[str, dict[str, Any]]]] = {
        "UI": [("transfer_to_object_parser", {"task": command})],
        "ObjectParser": [("parse_objects", {"objects": object_expressions(command, objects)}),
                         ("transfer_to_position_parser", {})],
        "PositionParser": [("parse_positions", {"positions": named_places(command)}),
                           ("transfer_to_function_generator", {})],
        "FunctionGenerator": [("write_code", {"code": program_for(command)
                                              or _unknown_instruction(command)}),
                              ("transfer_to_executor", {})],
        "Executor": [("execute_code", {})],
    }
    return calls.get(agent, [])


def _multi_agent(role: str, request: LLMRequest, key: CallKey) -> Answer:
    system = _text(request.messages[0])
    found = {k: p.findall(system) for k, p in _CONTEXT_LINE.items()}
    command = found["command"][-1].strip() if found["command"] else ""
    objects = _objects(f"objects = {found['objects'][-1]}") if found["objects"] else []
    calls = _chain_arguments(role, command, objects)
    if not request.tools:
        return (json.dumps(calls[0][1]) if calls else "{}"), []
    offered = {t["function"]["name"] for t in request.tools}
    return None, [ToolCall(id=f"call_{key.ordinal}_{i}", name=name, arguments=json.dumps(args))
                  for i, (name, args) in enumerate(calls) if name in offered]


def _tokens(text: str) -> int:
    return (len(text) + 3) // 4


class ScriptedBackend:
    """A deterministic, free stand-in model that answers capbench's own prompts."""

    name = "scripted"

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        system = next((_text(m) for m in request.messages if m.get("role") == "system"), "")
        role = _ROLE.search(system)
        strategy = role.group(1) if role else "unknown"
        if strategy == "cap":
            content, calls = _cap(role.group(2), request)
        elif strategy == "cot":
            content, calls = _cot(role.group(2), request)
        elif strategy == "multi_agent":
            content, calls = _multi_agent(role.group(2), request, key)
        else:
            content, calls = ("# the scripted model answers only capbench's strategy prompts, "
                              "whose system message starts with a 'Role:' line\n"), []
        prompt = "".join(_text(m) for m in request.messages)
        completion = (content or "") + "".join(c.arguments for c in calls)
        return LLMResponse(
            content=content, tool_calls=calls,
            finish_reason="tool_calls" if calls else "stop",
            model=f"scripted/{strategy}",
            usage=Usage(prompt_tokens=_tokens(prompt), completion_tokens=_tokens(completion)),
            cost_usd=0.0, latency_s=0.0,
        )
