"""`multi_agent`: the chain of *Improving LLM code generated policies using Multi-Agent
Reasoning Frameworks* (the multi-agent paper), UI -> ObjectParser -> PositionParser ->
FunctionGenerator -> Executor, Swarm-style (see `swarm.py`).

Shared context variables carry the command, the scene's objects, the UI's task summary,
the parsed objects and the positions (each: description -> Python expression, checked
by evaluating it against the scene with perception functions only, its value shown to
the agent), helper functions, the code and the errors. The Executor runs
`parsed_objects = {...}`, `positions = {...}`, the helpers and the code as one program;
if it fails and repairs are left, the error goes back to the FunctionGenerator. With
`tool_calling` off, the agents run in that fixed order, each answering with its
function's arguments as JSON, and the Executor step needs no model: the same functions,
the same flow. With tool calling on, an agent that answers in text without making its
handoff is not the end of the chain: what its text carries (the UI's summary, a parser's
mapping, the FunctionGenerator's program) is recorded as its function would have, and the
next agent of the paper's order takes over (an implicit handoff in the trace), so that a
model's tool-calling skill is not what the benchmark measures. In a `capbench chat`
session the conversation starts with the earlier exchanges (instruction, then the code
that ran), as a Swarm conversation carries on. Under `observation: image` (or `both`) the
command's message shows the top view, which every agent then sees in the conversation,
and the shared context lists no objects (or lists them).
"""

from __future__ import annotations

import ast
import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from capbench.core.errors import SandboxRejection
from capbench.isolation.check import ExecResult, check_code
from capbench.isolation.modeltext import ModelTextError, parse_python
from capbench.llm.base import EpisodeLLM, ModelSettings
from capbench.policy import swarm
from capbench.policy.answers import clean_code
from capbench.policy.base import Brief, Exchange, PolicyResult, history_messages
from capbench.policy.lmp import Session, load_prompt, open_session, role_header
from capbench.policy.observation import OBJECT_LIST, Observation
from capbench.policy.swarm import Agent, ContextVariables, Function, Result

if TYPE_CHECKING:
    from capbench.policy.api import RobotAPI

AGENT_FILES = {"UI": "ui", "ObjectParser": "object_parser",
               "PositionParser": "position_parser", "FunctionGenerator": "function_generator",
               "Executor": "executor"}
CHAIN = tuple(AGENT_FILES)
_NONE = "(none yet)"
# The shared context's objects when the agents see the picture alone.
NOT_LISTED = "not listed: see the picture"
# What an agent is shown of an evaluated expression's value, at most.
MAX_SHOWN_CHARS = 300

_STR = {"type": "string"}
_NO_ARGS: dict[str, Any] = {"type": "object", "properties": {}}


def _params(**props: dict[str, Any]) -> dict[str, Any]:
    return {"type": "object", "properties": props, "required": list(props)}


# Every tool the agents see: name -> (description, JSON schema of the arguments).
TOOLS: dict[str, tuple[str, dict[str, Any]]] = {
    "transfer_to_object_parser": (
        "Hand the command to the ObjectParser, with your summary of the task.",
        _params(task=_STR)),
    "parse_objects": (
        "Record the objects the command involves: description -> Python expression giving "
        "an object name or a list of names through the robot API, e.g. \"'red block'\" or "
        "\"[name for name in get_obj_names() if 'block' in name]\".",
        _params(objects={"type": "object", "additionalProperties": _STR})),
    "transfer_to_position_parser": ("Hand off to the PositionParser.", _NO_ARGS),
    "parse_positions": (
        "Record the places the command involves: description -> Python expression giving "
        "an [x, y] position through the robot API, e.g. denormalize_xy([0, 1]).",
        _params(positions={"type": "object", "additionalProperties": _STR})),
    "transfer_to_function_generator": ("Hand off to the FunctionGenerator.", _NO_ARGS),
    "define_helper": (
        "Record one helper function: its name and its full `def` source.",
        _params(name=_STR, code=_STR)),
    "write_code": ("Record the Python code that carries out the command.", _params(code=_STR)),
    "transfer_to_executor": ("Hand the code to the Executor.", _NO_ARGS),
    "execute_code": ("Run the recorded helpers and code on the robot.", _NO_ARGS),
}
AGENT_TOOLS: dict[str, tuple[str, ...]] = {
    "UI": ("transfer_to_object_parser",),
    "ObjectParser": ("parse_objects", "transfer_to_position_parser"),
    "PositionParser": ("parse_positions", "transfer_to_function_generator"),
    "FunctionGenerator": ("define_helper", "write_code", "transfer_to_executor"),
    "Executor": ("execute_code",),
}
# What parsing may evaluate: perception, never actions.
_ACTIONS = frozenset({"put_first_on_second", "goto_pos", "say"})
# Without tool calling, the function each agent answers for, in chain order.
FIXED_FUNCTIONS = {"UI": "transfer_to_object_parser", "ObjectParser": "parse_objects",
                   "PositionParser": "parse_positions", "FunctionGenerator": "write_code"}


@dataclass(frozen=True)
class ChainPrompts:
    instructions: dict[str, str]
    context: str
    no_tools: str

    @classmethod
    def load(cls, prompt_dir: Path, *, api_doc: bool = True) -> ChainPrompts:
        """`api_doc` keeps the robot API description in the agents that write code."""
        return cls(
            instructions={name: role_header(f"multi_agent/{name}")
                          + load_prompt(prompt_dir, f"multi_agent/{stem}.txt", api_doc=api_doc)
                          for name, stem in AGENT_FILES.items()},
            context=load_prompt(prompt_dir, "multi_agent/context.txt", api_doc=api_doc),
            no_tools=load_prompt(prompt_dir, "multi_agent/no_tools.txt", api_doc=api_doc),
        )


def program(context: ContextVariables) -> str:
    """What the Executor runs: parsed objects, positions, helpers, then the code."""
    parts = [f"{var} = {{{', '.join(f'{k!r}: {v}' for k, v in context.get(var, {}).items())}}}"
             for var in ("parsed_objects", "positions")]
    parts.extend(context.get("helper_functions", {}).values())
    parts.append(context.get("code", ""))
    return "\n".join(p.rstrip() for p in parts) + "\n"


def _shown(value: Any) -> str:
    if not value:
        return _NONE
    if isinstance(value, dict):
        return "\n".join(f"{k}: {v}" for k, v in value.items())
    if isinstance(value, list) and all(isinstance(v, str) and "\n" in v for v in value):
        return "\n".join(value)
    return str(value)


class _Chain:
    """One episode's agents and the functions they call, over shared context variables."""

    def __init__(self, prompts: ChainPrompts, settings: ModelSettings, session: Session,
                 namespace: dict[str, Any], max_repairs: int) -> None:
        self.prompts = prompts
        self.session = session
        self.namespace = namespace
        self.max_repairs = max_repairs
        self.last: ExecResult | None = None
        calls = {
            "transfer_to_object_parser": self.transfer_to_object_parser,
            "parse_objects": self.parse_objects,
            "transfer_to_position_parser": lambda ctx: self.handoff("PositionParser"),
            "parse_positions": self.parse_positions,
            "transfer_to_function_generator": lambda ctx: self.handoff("FunctionGenerator"),
            "define_helper": self.define_helper,
            "write_code": self.write_code,
            "transfer_to_executor": lambda ctx: self.handoff("Executor"),
            "execute_code": self.execute_code,
        }
        self.agents = {
            name: Agent(name=name, instructions=self._instructions(name),
                        model=settings.model_for(name),
                        functions=tuple(Function(f, *TOOLS[f], calls[f])
                                        for f in AGENT_TOOLS[name]))
            for name in CHAIN}

    def _instructions(self, name: str) -> Callable[[ContextVariables], str]:
        """Swarm-style instructions: the agent's prompt, then the shared context now."""
        def render(ctx: ContextVariables) -> str:
            shown = {key: _shown(ctx.get(key)) for key in (
                "command", "objects", "task", "parsed_objects", "positions",
                "helper_functions", "code", "errors")}
            return f"{self.prompts.instructions[name]}\n\n{self.prompts.context.format(**shown)}"
        return render

    def handoff(self, name: str, value: str | None = None, **updates: Any) -> Result:
        return Result(value or f"{name} takes over.", self.agents[name], updates)

    def implicit_handoff(self, agent: Agent, answer: str, ctx: ContextVariables) -> Result:
        """An agent answered in text without its handoff: keep what the text carries and
        pass on in the paper's order; the Executor runs the code (which may send it back
        for repair)."""
        if agent.name == "Executor":
            result = self.execute_code(ctx)
            via = "implicit (execute_code)"
        else:
            following = self.agents[CHAIN[CHAIN.index(agent.name) + 1]]
            function = agent.function(FIXED_FUNCTIONS[agent.name])
            assert function is not None  # FIXED_FUNCTIONS names one of the agent's tools
            found = swarm.arguments_from_text(function, answer)
            if found is None:
                result = Result(f"{following.name} takes over.", following)
            else:
                recorded = swarm.call_function(self.session, agent, function.name,
                                               json.dumps(found), ctx, note_handoff=False)
                result = Result(f"{function.name} returned: {recorded.value}", following,
                                recorded.context_variables)
            via = "implicit"
        if result.agent is not None:
            self.session.note("handoff", agent.name, to=result.agent.name, via=via,
                              context_keys=sorted(result.context_variables))
        return result

    def transfer_to_object_parser(self, ctx: ContextVariables, task: str) -> Result:
        return self.handoff("ObjectParser", task=str(task))

    def parse_objects(self, ctx: ContextVariables, objects: dict[str, str]) -> Result:
        return self._parse("ObjectParser", "parsed_objects", objects, self._object_problem)

    def parse_positions(self, ctx: ContextVariables, positions: dict[str, str]) -> Result:
        return self._parse("PositionParser", "positions", positions, _position_problem)

    def _parse(self, agent: str, var: str, entries: Any,
               problem: Callable[[Any], str | None]) -> Result:
        """Record description -> expression entries once each evaluates to a fitting value."""
        if not isinstance(entries, dict):
            return Result(f"error: {var} must map each description to a Python expression")
        shown = []
        for name, expr in entries.items():
            try:
                parse_python(str(expr), mode="eval")
            except ModelTextError as exc:
                return Result(f"error: {_capped(repr(name))}: {_capped(repr(expr))} is not a "
                              f"Python expression ({exc})")
            perception = [k for k in self.session.code.functions if k not in _ACTIONS]
            result = self.session.run_code(agent, f"ret_val = {expr}\n", names=perception,
                                           returns=("ret_val",))
            value = result.values.get("ret_val")
            trouble = (f"{result.status}: {result.error}" if result.status != "completed"
                       else problem(value))
            if trouble:
                return Result(f"error: {name!r} = {expr}: {trouble}")
            shown.append(f"{name}: {expr} -> {_value(value)}")
        found = {str(k): str(v) for k, v in entries.items()}
        return Result("Recorded:\n" + "\n".join(shown), None, {var: found})

    def _object_problem(self, value: Any) -> str | None:
        names = value if isinstance(value, list | tuple) else [value]
        if not all(isinstance(n, str) for n in names):
            return "not an object name or a list of names"
        unknown = [n for n in names if n not in self.namespace["get_obj_names"]()]
        return _capped(f"not objects of the scene: {unknown}") if unknown else None

    def define_helper(self, ctx: ContextVariables, name: str, code: str) -> Result:
        source = clean_code(str(code))
        try:
            tree = parse_python(source)
            check_code(source)
        except (ModelTextError, SandboxRejection) as exc:
            return Result(f"error: helper {_capped(repr(name))} is not valid code: {exc}")
        if not any(isinstance(n, ast.FunctionDef) and n.name == name for n in tree.body):
            return Result(f"error: the code does not define a function named {name!r}")
        helpers = {**ctx.get("helper_functions", {}), str(name): source}
        return Result(f"Recorded helper {name}.", None, {"helper_functions": helpers})

    def write_code(self, ctx: ContextVariables, code: str) -> Result:
        return Result("Recorded the code.", None, {"code": clean_code(str(code))})

    def execute_code(self, ctx: ContextVariables) -> Result:
        if ctx.get("code", "").strip():
            self.last = self.session.run_code("Executor", program(ctx))
            if self.last.status == "completed":
                return Result("The code ran to its end.", None, {"finished": True})
            error = f"{self.last.status}: {self.last.error}"
        else:
            error = "there is no code to run yet"
        errors = [*ctx.get("errors", []), error]
        if ctx.get("repairs", 0) >= self.max_repairs:
            return Result(f"error: {error}; no repairs left.", None,
                          {"finished": True, "errors": errors})
        return self.handoff("FunctionGenerator", f"error: {error}. Fix the code.",
                            errors=errors, repairs=ctx.get("repairs", 0) + 1)


def _position_problem(value: Any) -> str | None:
    try:
        points = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return _capped(f"{value!r} is not a position")
    if points.shape == (2,) or (points.ndim == 2 and points.shape[1] == 2):
        return None
    return f"a position is [x, y] (or a list of them), not an array of shape {points.shape}"


def _value(value: Any) -> str:
    """An evaluated object or position, short, for the agent to read."""
    if isinstance(value, str) or (isinstance(value, list | tuple)
                                  and all(isinstance(v, str) for v in value)):
        return _capped(repr(value))
    return _capped(repr(np.round(np.asarray(value, dtype=float), 3).tolist()))


def _capped(text: str) -> str:
    """Values and errors the code produced, cut so that they cannot swell a prompt."""
    return text if len(text) <= MAX_SHOWN_CHARS else text[:MAX_SHOWN_CHARS] + "..."


def _finished(ctx: ContextVariables) -> bool:
    return bool(ctx.get("finished"))


@dataclass(frozen=True)
class MultiAgentStrategy:
    """The multi-agent paper's five-agent chain with Swarm-style handoffs."""

    settings: ModelSettings
    prompts: ChainPrompts
    tool_calling: bool
    max_repairs: int
    max_turns: int
    time_limit_s: float | None
    name: str = "multi_agent"
    history: tuple[Exchange, ...] = ()
    observation: Observation = OBJECT_LIST

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        namespace = api.namespace()
        session = open_session(self.name, llm, self.settings, self.time_limit_s, namespace)
        chain = _Chain(self.prompts, self.settings, session, namespace, self.max_repairs)
        objects = (list(namespace["get_obj_names"]()) if self.observation.lists_objects
                   else NOT_LISTED)
        ctx: ContextVariables = {"command": brief.instruction, "objects": objects,
                                 "repairs": 0}
        command = {"role": "user", "content": brief.instruction}
        messages: list[dict[str, Any]] = [*history_messages(self.history),
                                          self.observation.show(command, api)]
        if self.tool_calling:
            swarm.run(session, chain.agents["UI"], messages, ctx, until=_finished,
                      max_turns=self.max_turns, on_text=chain.implicit_handoff)
        else:
            self._fixed_chain(chain, messages, ctx)
        if chain.last is None and ctx.get("code", "").strip():
            session.note("note", "Executor", outcome="the agents stopped before running "
                         "their code; the Executor runs it")
            chain.execute_code({**ctx, "repairs": self.max_repairs})
        repairs = int(ctx.get("repairs", 0))
        if chain.last is None:
            session.note("note", "Executor", outcome="the agents wrote no code")
            return PolicyResult(status="completed", code=None, error="the agents wrote no code",
                                trace=session.trace, repairs=repairs)
        return replace(session.policy_result(program(ctx), chain.last), repairs=repairs)

    def _fixed_chain(self, chain: _Chain, messages: list[dict[str, Any]],
                     ctx: ContextVariables) -> None:
        """Each agent once, in order; then execute, and repair while errors and budget last."""
        for name, following in zip(CHAIN[:-1], CHAIN[1:], strict=True):
            if self._answer(chain, name, messages, ctx).agent is None:
                chain.session.note("handoff", name, to=following, via="fixed order")
        while not ctx.get("finished"):
            result = chain.execute_code(ctx)
            ctx.update(result.context_variables)
            if result.agent is not None:
                chain.session.note("handoff", "Executor", to=result.agent.name,
                                   via="execute_code")
                messages.append({"role": "user", "content": result.value})
                self._answer(chain, "FunctionGenerator", messages, ctx)
                chain.session.note("handoff", "FunctionGenerator", to="Executor",
                                   via="fixed order")

    def _answer(self, chain: _Chain, name: str, messages: list[dict[str, Any]],
                ctx: ContextVariables) -> Result:
        agent = chain.agents[name]
        function = agent.function(FIXED_FUNCTIONS[name])
        assert function is not None  # FIXED_FUNCTIONS names one of the agent's tools
        return swarm.answer_with_arguments(chain.session, agent, function, messages, ctx,
                                           no_tools=self.prompts.no_tools)
