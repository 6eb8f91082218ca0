"""Shared machinery of language-model programs (LMPs), after Code as Policies (CaP).

An LMP is a few-shot prompt (`objects = [...]`, `# instruction.` comments, code) that a
model continues with code, which then runs in the sandbox. CaP's LMPs were text
completions cut by stop tokens; chat models instead answer a system + user message pair
and may wrap the code in fences, repeat the query or start another example, so
`continuation_code` trims all three. `FunctionGenerator` is CaP's recursive fgen: any
function the code calls but nobody defined is written by the model from its call site,
and so are the functions those bodies call, down to a bounded depth.

`Session` is the per-episode bookkeeping every strategy shares: it asks the model,
records each call, code and sandbox error in the trace, and remembers an `LLMError`
raised inside sandboxed code so that it can propagate past the sandbox.
"""

from __future__ import annotations

import ast
import builtins
import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from capbench.errors import ConfigError, LLMError
from capbench.llm.base import EpisodeLLM, LLMResponse, ModelSettings
from capbench.observe import TraceLog
from capbench.policy import sandbox
from capbench.policy.base import PolicyResult, PolicyStatus, llm_call_event
from capbench.record import TraceEvent, TraceKind

DEFAULT_PROMPT_DIR = Path(__file__).resolve().parents[2] / "prompts"
_ROLE_LINE = "Role: {role}\n"
_INCLUDE = "@include "
_FENCE = re.compile(r"```[^\n`]*\n(.*?)(?:```|$)", re.DOTALL)


def prompt_dir_or_default(prompt_dir: Path | None) -> Path:
    """The prompt folder to use; a missing one is a config error with the fix."""
    folder = prompt_dir if prompt_dir is not None else DEFAULT_PROMPT_DIR
    if not folder.is_dir():
        raise ConfigError(
            f"prompt folder {folder} does not exist; set strategy.options.prompt_dir to the "
            "repository's prompts/ folder (or a copy of it)"
        )
    return folder


def load_prompt(prompt_dir: Path, relpath: str) -> str:
    """One prompt file's text, with each `@include <relpath>` line replaced by that file.

    Includes let several prompts share one description of the robot API. A missing file
    names the path to create.
    """
    path = prompt_dir / relpath
    if not path.is_file():
        raise ConfigError(f"prompt file {path} is missing; strategy.options.prompt_dir must "
                          f"hold {relpath}")
    lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    return "".join(load_prompt(prompt_dir, line.split(maxsplit=1)[1].strip())
                   if line.startswith(_INCLUDE) else line for line in lines)


def role_header(role: str) -> str:
    """The first line of every system message: names the strategy and the LMP or agent.

    It tells a real model which part it plays, and lets the scripted stand-in model
    recognise the prompt it is answering.
    """
    return _ROLE_LINE.format(role=role)


def scene_context(namespace: dict[str, Any]) -> str:
    """CaP's context line, `objects = ['blue block', ...]`, from the API's object names."""
    return f"objects = {list(namespace['get_obj_names']())}"


def split_last_fenced_block(text: str) -> tuple[str, str] | None:
    """(text before, contents) of the last markdown code block in `text`, if any."""
    blocks = list(_FENCE.finditer(text))
    if not blocks:
        return None
    return text[: blocks[-1].start()], blocks[-1].group(1)


def continuation_code(text: str, *, echoes: tuple[str, ...], stops: tuple[str, ...]) -> str:
    """The code of a chat answer to an LMP prompt, as CaP's completion would have been.

    Strips fences (and a leading `import numpy as np`) via the sandbox's `clean_code`,
    drops leading lines that merely repeat the prompt's context or query (`echoes`), and
    cuts at the first line starting with a stop marker (the model starting a new example).
    """
    lines = sandbox.clean_code(text).splitlines()
    while lines and (not lines[0].strip() or lines[0].strip() in echoes):
        lines.pop(0)
    for i, line in enumerate(lines):
        if i > 0 and any(line.startswith(stop) for stop in stops):
            lines = lines[:i]
            break
    return "\n".join(lines).rstrip() + "\n" if lines else ""


def open_session(strategy: str, llm: EpisodeLLM | None, settings: ModelSettings,
                 time_limit_s: float | None) -> Session:
    """A session for one episode; a model-based strategy run without a model is refused."""
    if llm is None:
        raise ConfigError(f"strategy {strategy!r} needs a model: set `model:` (and a backend) "
                          "in the config, or use strategy `oracle`")
    return Session(llm=llm, settings=settings, time_limit_s=time_limit_s)


class LMPFailure(Exception):
    """Raised inside running code when a nested LMP or fgen step failed; carries why."""

    def __init__(self, caller: str, status: PolicyStatus, error: str) -> None:
        super().__init__(f"{caller}: {error}")
        self.caller = caller
        self.status = status
        self.error = error


@dataclass
class Session:
    """One episode's model access and trace, shared by a strategy's LMPs or agents."""

    llm: EpisodeLLM
    settings: ModelSettings
    time_limit_s: float | None = None
    trace: list[TraceEvent] = field(default_factory=TraceLog)
    llm_error: LLMError | None = None
    root_failure: LMPFailure | None = None

    def ask(self, caller: str, messages: list[dict[str, Any]], *,
            tools: list[dict[str, Any]] | None = None) -> LLMResponse:
        """One model call, traced. An `LLMError` is remembered, then re-raised."""
        request = self.settings.request(messages, agent=caller, tools=tools)
        try:
            response = self.llm.complete(request, caller=caller)
        except LLMError as exc:
            self.llm_error = self.llm_error or exc
            raise
        self.trace.append(llm_call_event(self.llm.calls[-1]))
        return response

    def note(self, kind: TraceKind, name: str, **detail: Any) -> None:
        self.trace.append(TraceEvent(kind=kind, name=name, detail=detail))

    def run_code(self, caller: str, code: str, namespace: dict[str, Any], *,
                 top_level: bool = False) -> sandbox.ExecResult:
        """Run `code` in the sandbox, tracing the code and any failure.

        Only the top-level program gets the time limit: nested runs happen inside it.
        """
        self.note("code", caller, code=code)
        limit = self.time_limit_s if top_level else None
        result = sandbox.execute(code, namespace, time_limit_s=limit)
        if self.llm_error is not None:
            raise self.llm_error
        if result.status != "completed":
            self.note("sandbox_error", caller, status=result.status, error=result.error)
        return result

    def fail_nested(self, caller: str, result: sandbox.ExecResult) -> LMPFailure:
        """The exception a nested LMP raises into the running code; the first is kept."""
        failure = LMPFailure(caller, result.status, result.error or result.status)
        self.root_failure = self.root_failure or failure
        return failure

    def policy_result(self, code: str | None, result: sandbox.ExecResult) -> PolicyResult:
        """The strategy's answer; a nested refusal or timeout keeps its own status."""
        status: PolicyStatus = result.status
        error = result.error
        root = self.root_failure
        if status == "code_error" and root is not None and root.status != "code_error":
            status, error = root.status, str(root)
        return PolicyResult(status=status, code=code, error=error, trace=self.trace)


@dataclass(frozen=True)
class LMPSpec:
    """How one LMP builds its prompt and returns, as in CaP's per-LMP config."""

    name: str
    prompt: str
    include_context: bool
    has_return: bool
    return_val_name: str = "ret_val"
    query_prefix: str = "# "
    query_suffix: str = "."
    stops: tuple[str, ...] = ("objects = [",)

    def query_line(self, query: str) -> str:
        return f"{self.query_prefix}{query}{self.query_suffix}"

    def messages(self, system: str, query: str, context: str,
                 history: str = "") -> list[dict[str, Any]]:
        """System and user message; `history` (earlier exchanges) follows the examples."""
        user = self.prompt.rstrip("\n")
        if history:
            user += f"\n\n{history.rstrip()}"
        if self.include_context and context:
            user += f"\n\n{context}"
        user += f"\n{self.query_line(query)}"
        return [{"role": "system", "content": system}, {"role": "user", "content": user}]

    def code_from(self, text: str, query: str, context: str) -> str:
        return continuation_code(text, echoes=(context.strip(), self.query_line(query)),
                                 stops=self.stops)


class _CallSites(ast.NodeVisitor):
    """CaP's FunctionParser: calls of plain names, preferring their assignment form."""

    def __init__(self) -> None:
        self.calls: dict[str, str] = {}
        self.assigns: dict[str, str] = {}
        self.bound: set[str] = set()

    def visit_Call(self, node: ast.Call) -> None:
        if isinstance(node.func, ast.Name):
            self.calls.setdefault(node.func.id, ast.unparse(node))
        self.generic_visit(node)

    def visit_Assign(self, node: ast.Assign) -> None:
        if isinstance(node.value, ast.Call) and isinstance(node.value.func, ast.Name):
            self.assigns.setdefault(node.value.func.id, ast.unparse(node))
        self.generic_visit(node)

    def visit_Name(self, node: ast.Name) -> None:
        if isinstance(node.ctx, ast.Store):
            self.bound.add(node.id)

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self.bound.add(node.name)
        self.bound.update(a.arg for a in ast.walk(node.args) if isinstance(a, ast.arg))
        self.generic_visit(node)

    def signatures(self) -> Iterator[tuple[str, str]]:
        for name, call in self.calls.items():
            if name not in self.bound:
                yield name, self.assigns.get(name, call)


def undefined_calls(code: str, known: Callable[[str], bool]) -> list[tuple[str, str]]:
    """(name, signature) of every function `code` calls that neither it nor `known` defines.

    Code that does not parse has none: the sandbox will report its syntax error.
    """
    try:
        tree = ast.parse(code)
    except SyntaxError:
        return []
    sites = _CallSites()
    sites.visit(tree)
    return [(n, s) for n, s in sites.signatures() if not known(n) and not hasattr(builtins, n)]


@dataclass
class FunctionGenerator:
    """CaP's fgen: writes undefined functions from their call sites, recursively.

    `max_depth` bounds the recursion (CaP's had none): 1 lets fgen write the functions
    the program calls, 2 also the functions those call, and so on; 0 turns fgen off.
    """

    spec: LMPSpec
    system: str
    session: Session
    max_depth: int

    def new_functions(self, code: str, scope: dict[str, Any], depth: int = 0) -> dict[str, Any]:
        """Define every function `code` needs that `scope` lacks; return them by name."""
        new: dict[str, Any] = {}
        if depth >= self.max_depth:
            return new
        for name, signature in undefined_calls(code, lambda n: n in scope or n in new):
            new.update(self._write(name, signature, {**scope, **new}, depth))
        return new

    def _write(self, name: str, signature: str, scope: dict[str, Any],
               depth: int) -> dict[str, Any]:
        messages = self.spec.messages(self.system, signature, "")
        answer = self.session.ask(self.spec.name, messages).content or ""
        source = self.spec.code_from(answer, signature, "")
        self.session.note("note", self.spec.name, query=self.spec.query_line(signature),
                          depth=depth + 1)
        children = self.new_functions(_body_of(source, name), scope, depth + 1)
        # Defined after its children, so that their names resolve in its globals (as CaP
        # re-executes the parent once the children exist).
        namespace = {**scope, **children}
        result = self.session.run_code(f"{self.spec.name}:{name}", source, namespace)
        if result.status != "completed":
            raise self.session.fail_nested(self.spec.name, result)
        if not callable(namespace.get(name)):
            error = sandbox.ExecResult(status="code_error",
                                       error=f"fgen's code does not define {name}()")
            self.session.note("sandbox_error", self.spec.name, status="code_error",
                              error=error.error)
            raise self.session.fail_nested(self.spec.name, error)
        return {**children, name: namespace[name]}


def _body_of(source: str, name: str) -> str:
    """The body of function `name` in `source` (where its own callees are found)."""
    try:
        tree = ast.parse(source)
    except SyntaxError:
        return ""
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return "\n".join(ast.unparse(stmt) for stmt in node.body)
    return source
