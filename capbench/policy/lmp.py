"""Shared machinery of language-model programs (LMPs), after Code as Policies (CaP).

An LMP is a few-shot prompt (`objects = [...]`, `# instruction.` comments, code) that a
model continues with code, which then runs in the episode's code process. CaP's LMPs were
text completions cut by stop tokens; chat models instead answer a system + user message
pair and may wrap the code in fences, repeat the query or start another example, so
`answers.continuation_code` trims all three. `FunctionGenerator` is CaP's recursive fgen: any
function the code calls but nobody defined is written by the model from its call site,
and so are the functions those bodies call, down to a bounded depth.

`Session` is the per-episode bookkeeping every strategy shares: it asks the model, runs
code through the episode's `CodeRunner`, records each call, code and sandbox error in the
trace, and remembers an `LLMError` raised inside running code so that it can propagate
past it. A request the provider refuses (`LLMRequestRefused`) after the episode's first
one carries model output (an oversized query of the code, a call site, an answer): it is
the policy's failure, not the provider's. A call past the episode's limits
(`EpisodeLimits`, enforced by `EpisodeLLM`) or an fgen level past its new functions ends
the episode at once as `ModelUseLimit`, even from inside running code.
"""

from __future__ import annotations

import ast
import builtins
from collections import Counter
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from capbench.core.data import data_dir
from capbench.core.errors import (
    CodeProcessFailure,
    ConfigError,
    LLMError,
    LLMRequestRefused,
    ModelUseLimit,
    PolicyFailure,
)
from capbench.isolation.check import PROVIDED_NAMES, ExecResult
from capbench.isolation.code_process import CodeRunner, open_code
from capbench.isolation.modeltext import ModelTextError, parse_python
from capbench.llm.base import EpisodeLLM, LLMResponse, ModelSettings
from capbench.policy.answers import continuation_code
from capbench.policy.base import PolicyResult, PolicyStatus, llm_call_event
from capbench.results.observe import TraceLog
from capbench.results.record import TraceEvent, TraceKind

DEFAULT_PROMPT_DIR = data_dir("prompts")
_ROLE_LINE = "Role: {role}\n"
_INCLUDE = "@include "
# A line `@api_doc` stands for the robot API description, present only when the strategy's
# `api_doc` option is on: what a strategy is told is a setting (docs/config.md).
_API_DOC = "@api_doc"
API_DOC_FILE = "common/robot_api.txt"
FewShot = Literal["script", "turns"]


def prompt_dir_or_default(prompt_dir: Path | None) -> Path:
    """The prompt folder to use; a missing one is a config error with the fix."""
    folder = prompt_dir if prompt_dir is not None else DEFAULT_PROMPT_DIR
    if not folder.is_dir():
        raise ConfigError(
            f"prompt folder {folder} does not exist; set strategy.options.prompt_dir to a "
            "copy of capbench's prompts/ folder (a path relative to the config file), or "
            "leave it out to use the prompts capbench ships with"
        )
    return folder


def load_prompt(prompt_dir: Path, relpath: str, *, api_doc: bool) -> str:
    """One prompt file's text, with each `@include <relpath>` line replaced by that file
    and each `@api_doc` line by the robot API description when `api_doc` is on (else
    dropped).

    Includes let several prompts share their few-shot examples. A missing file names the
    path to create.
    """
    path = prompt_dir / relpath
    if not path.is_file():
        raise ConfigError(f"prompt file {path} is missing; strategy.options.prompt_dir must "
                          f"hold {relpath}")

    def expand(line: str) -> str:
        if line.startswith(_INCLUDE):
            return load_prompt(prompt_dir, line.split(maxsplit=1)[1].strip(), api_doc=api_doc)
        if line.strip() == _API_DOC:
            return load_prompt(prompt_dir, API_DOC_FILE, api_doc=api_doc) if api_doc else ""
        return line

    return "".join(expand(line) for line in path.read_text(encoding="utf-8")
                   .splitlines(keepends=True))


def role_header(role: str) -> str:
    """The first line of every system message: names the strategy and the LMP or agent.

    It tells a real model which part it plays, and lets the scripted stand-in model
    recognise the prompt it is answering.
    """
    return _ROLE_LINE.format(role=role)


def scene_context(namespace: dict[str, Any]) -> str:
    """CaP's context line, `objects = ['blue block', ...]`, from the API's object names."""
    return f"objects = {list(namespace['get_obj_names']())}"


def open_session(strategy: str, llm: EpisodeLLM | None, settings: ModelSettings,
                 time_limit_s: float | None, functions: Mapping[str, Any]) -> Session:
    """A session for one episode, with a fresh code runner over `functions` (the robot
    API); a model-based strategy run without a model is refused."""
    if llm is None:
        raise ConfigError(f"strategy {strategy!r} needs a model: set `model:` (and a backend) "
                          "in the config, or use strategy `oracle`")
    return Session(llm=llm, settings=settings, code=open_code(functions, time_limit_s))


class LMPFailure(Exception):
    """Raised inside running code when a nested LMP or fgen step failed; carries why."""

    def __init__(self, caller: str, status: PolicyStatus, error: str) -> None:
        super().__init__(f"{caller}: {error}")
        self.caller = caller
        self.status = status
        self.error = error


@dataclass
class Session:
    """One episode's model access, code runner and trace, shared by its LMPs or agents."""

    llm: EpisodeLLM
    settings: ModelSettings
    code: CodeRunner
    trace: list[TraceEvent] = field(default_factory=TraceLog)
    llm_error: LLMError | None = None
    root_failure: LMPFailure | None = None
    refusal: LMPFailure | None = None  # a request of the code refused: the episode's verdict
    _running: int = 0

    def ask(self, caller: str, messages: list[dict[str, Any]], *,
            tools: list[dict[str, Any]] | None = None) -> LLMResponse:
        """One model call, traced. An `LLMError` is remembered, then re-raised; a refusal
        of a request made while model code runs is the code's failure instead."""
        request = self.settings.request(messages, agent=caller, tools=tools)
        made = len(self.llm.calls)
        try:
            response = self.llm.complete(request, caller=caller)
        except ModelUseLimit as exc:
            if len(self.llm.calls) > made:  # answered, and past the tokens or USD
                self.trace.append(llm_call_event(self.llm.calls[-1]))
            raise self.over_limit(caller, exc) from None
        except LLMRequestRefused as exc:
            self._refused(caller, exc)
            raise
        except LLMError as exc:
            self.llm_error = self.llm_error or exc
            raise
        self.trace.append(llm_call_event(self.llm.calls[-1]))
        if response.unusable is not None:
            self._policy_fault(caller, f"the model's answer cannot be used: {response.unusable}")
        return response

    def _refused(self, caller: str, exc: LLMRequestRefused) -> None:
        """Who is to blame for a refused request: capbench for the episode's first prompt
        (`llm_error`), the policy for any later one, which carries model output (code,
        call sites, answers): a failure raised into running code, or ending the episode."""
        if not any(event.kind == "llm_call" for event in self.trace):
            self.llm_error = self.llm_error or exc
            return
        self._policy_fault(caller,
                           f"the provider refused a request the policy's own output caused: {exc}")

    def _policy_fault(self, caller: str, reason: str) -> None:
        """The policy's failure, counted even if running code catches it: raised into the
        code as an `LMPFailure`, or ending the episode as a code error."""
        if self._running:
            failure = LMPFailure(caller, "code_error", reason)
            self.root_failure = self.root_failure or failure
            self.refusal = self.refusal or failure
            raise failure from None
        ended = PolicyFailure("code_error", reason)
        ended.trace = self.trace
        raise ended from None

    def over_limit(self, caller: str, exc: ModelUseLimit) -> ModelUseLimit:
        """`exc`, traced and carrying the trace so far, to raise: it ends the episode."""
        self.note("note", caller, outcome=f"stopped: {exc.reason}")
        exc.trace = self.trace
        return exc

    def note(self, kind: TraceKind, name: str, **detail: Any) -> None:
        self.trace.append(TraceEvent(kind=kind, name=name, detail=detail))

    def run_code(self, caller: str, code: str, *, names: Collection[str] | None = None,
                 variables: Mapping[str, Any] | None = None, returns: Sequence[str] = (),
                 export: Sequence[str] = ()) -> ExecResult:
        """Run `code` in the episode's code process, tracing the code and any failure.

        `names` (default: every function of the runner) are the worker functions it may
        call. A dead code process raises `CodeProcessFailure`, which ends the episode.
        """
        self.note("code", caller, code=code)
        visible = self.code.functions.keys() if names is None else names
        self._running += 1
        try:
            result = self.code.run(code, names=visible, variables=variables, returns=returns,
                                   export=export)
        except CodeProcessFailure as exc:
            if not exc.trace:
                self.note("sandbox_error", caller, status=exc.status, error=exc.reason)
                exc.trace, exc.code = self.trace, code
            raise
        except ModelUseLimit as exc:
            exc.code = code  # raised through every level of running code: the outermost wins
            raise
        finally:
            self._running -= 1
        if self.llm_error is not None:
            raise self.llm_error
        if result.status != "completed":
            self.note("sandbox_error", caller, status=result.status, error=result.error)
        return result

    def fail_nested(self, caller: str, result: ExecResult) -> LMPFailure:
        """The exception a nested LMP raises into the running code; the first is kept."""
        failure = LMPFailure(caller, result.status, result.error or result.status)
        self.root_failure = self.root_failure or failure
        return failure

    def policy_result(self, code: str | None, result: ExecResult) -> PolicyResult:
        """The strategy's answer; a nested refusal or timeout keeps its own status, and a
        provider's refusal of the code's request makes it a code error even if caught."""
        status: PolicyStatus = result.status
        error = result.error
        if self.refusal is not None and status == "completed":
            status, error = "code_error", str(self.refusal)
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
    fewshot: FewShot = "script"

    def query_line(self, query: str) -> str:
        return f"{self.query_prefix}{query}{self.query_suffix}"

    def ask(self, query: str, context: str) -> str:
        """The query's lines, which end the last user message: the context (when this LMP
        takes it and the scene gives one), then the query line."""
        line = self.query_line(query)
        return f"{context}\n{line}" if self.include_context and context else line

    def messages(self, system: str | None, query: str, context: str,
                 history: str = "") -> list[dict[str, Any]]:
        """`script`: the whole few-shot script and the query as one user message to
        continue, as CaP's completion prompts were. `turns`: each example as a user /
        assistant pair, then the query (the usual chat port); the script's import lines
        go to the system message, where `{imports}` marks their place. `history`, the
        session's earlier exchanges (`capbench chat`), comes after the examples.

        Without a system message (`system` None: a prompt folder with no system file, as
        CaP's own), the script alone is sent, and in `turns` its import lines open the
        first user message."""
        ask = self.ask(query, context)
        if history:
            ask = f"{history.rstrip()}\n\n{ask}"
        opening = [] if system is None else [{"role": "system", "content": system}]
        if self.fewshot == "script":
            gap = "\n\n" if (self.include_context and context) or history else "\n"
            user = self.prompt.rstrip("\n") + gap + ask
            return [*opening, {"role": "user", "content": user}]
        header, examples = split_examples(self.prompt, include_context=self.include_context,
                                          query_prefix=self.query_prefix)
        if system is not None:
            opening = [{"role": "system", "content": system.replace("{imports}", header)}]
        turns = [(example.query, example.code) for example in examples]
        if system is None and header:
            turns = [(f"{header}\n\n{query}", code) for query, code in turns[:1]] + turns[1:]
            ask = ask if turns else f"{header}\n\n{ask}"
        messages = list(opening)
        for user, code in turns:
            messages += [{"role": "user", "content": user},
                         {"role": "assistant", "content": code}]
        return [*messages, {"role": "user", "content": ask}]

    def code_from(self, text: str, query: str, context: str) -> str:
        return continuation_code(text, echoes=(context.strip(), self.query_line(query)),
                                 stops=self.stops)


@dataclass(frozen=True)
class Example:
    """One few-shot example of an LMP script: its query lines and its code."""

    query: str
    code: str


def split_examples(prompt: str, *, include_context: bool,
                   query_prefix: str) -> tuple[str, list[Example]]:
    """(the script's header, its examples) of a CaP-style few-shot script.

    An example starts at an `objects = [...]` line for LMPs that take the scene, else at
    a line starting with the query prefix; its query is that line and the comment lines
    right after it, its code the lines up to the next example. The header (imports) is
    everything before the first example.
    """
    starts = ("objects = [",) if include_context else (query_prefix,)
    header: list[str] = []
    examples: list[tuple[list[str], list[str]]] = []
    for line in prompt.rstrip().splitlines():
        if line.startswith(starts):
            examples.append(([line], []))
        elif not examples:
            header.append(line)
        elif not examples[-1][1] and line.startswith("# "):
            examples[-1][0].append(line)
        elif line.strip() or examples[-1][1]:
            examples[-1][1].append(line)
    return "\n".join(header).strip(), [
        Example("\n".join(q), "\n".join(code).rstrip() + "\n") for q, code in examples]


# The field that holds the name each kind of node binds (`ast.alias` aside).
_BINDING_FIELDS: dict[type[ast.AST], str] = {
    ast.FunctionDef: "name", ast.AsyncFunctionDef: "name", ast.ClassDef: "name",
    ast.arg: "arg", ast.ExceptHandler: "name", ast.MatchAs: "name", ast.MatchStar: "name",
    ast.MatchMapping: "rest",
}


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

    def visit(self, node: ast.AST) -> None:
        """Note a name bound by anything but an assignment (a def, a class, an argument,
        an import, an `except ... as`, a `match` capture): code that binds `f` one of these
        ways and calls it needs no function written for it (CaP's parser saw only `def`
        and `=`)."""
        if isinstance(node, ast.alias):
            self.bound.add(node.asname or node.name.partition(".")[0])
        elif (field := _BINDING_FIELDS.get(type(node))) and getattr(node, field):
            self.bound.add(getattr(node, field))
        super().visit(node)

    def signatures(self) -> Iterator[tuple[str, str]]:
        for name, call in self.calls.items():
            if name not in self.bound:
                yield name, self.assigns.get(name, call)


def undefined_calls(code: str, known: Callable[[str], bool]) -> list[tuple[str, str]]:
    """(name, signature) of every function `code` calls that neither it nor `known` defines.

    Code that cannot be read has none: the sandbox will report why (a syntax error, or
    code too large or too deep, `modeltext`), when it is run.
    """
    try:
        tree = parse_python(code)
    except ModelTextError:
        return []
    sites = _CallSites()
    sites.visit(tree)
    # Builtins and what the sandbox provides (`np`, `LineString`, `rotate`, ...) are known.
    return [(n, s) for n, s in sites.signatures()
            if not known(n) and not hasattr(builtins, n) and n not in PROVIDED_NAMES]


@dataclass
class FunctionGenerator:
    """CaP's fgen: writes undefined functions from their call sites, recursively.

    `max_depth` bounds the recursion (CaP's had none): 1 lets fgen write the functions
    the program calls, 2 also the functions those call, and so on; 0 turns fgen off.
    `max_per_level` bounds its breadth: the new functions of one level (depth) over the
    whole episode, so that code calling 20 undefined names, each body calling 20 more,
    fails before any is written instead of making 420 calls. The functions live in the
    code process, exported for every later run of the episode.
    """

    spec: LMPSpec
    system: str | None
    session: Session
    max_depth: int
    max_per_level: int | None = None
    written: Counter[int] = field(default_factory=Counter)  # level -> functions written

    def new_functions(self, code: str, known: Collection[str], depth: int = 0) -> set[str]:
        """Define every function `code` needs that `known` lacks; return their names."""
        new: set[str] = set()
        if depth >= self.max_depth:
            return new
        needed = undefined_calls(code, lambda n: n in known)
        self._admit(len(needed), depth + 1)
        for name, signature in needed:
            if name not in new:
                new |= self._write(name, signature, {*known, *new}, depth)
        return new

    def _admit(self, count: int, level: int) -> None:
        """Count `count` more functions at `level`; past `max_per_level`, none is written."""
        if not count or self.max_per_level is None:
            return
        if self.written[level] + count > self.max_per_level:
            reason = (f"fgen was asked for {count} new functions at level {level}, after "
                      f"{self.written[level]}; one level of an episode may have at most "
                      f"{self.max_per_level} (strategy.options.fgen_max_functions)")
            raise self.session.over_limit(self.spec.name, ModelUseLimit(reason))
        self.written[level] += count

    def _write(self, name: str, signature: str, known: set[str], depth: int) -> set[str]:
        messages = self.spec.messages(self.system, signature, "")
        answer = self.session.ask(self.spec.name, messages).content or ""
        source = self.spec.code_from(answer, signature, "")
        self.session.note("note", self.spec.name, query=self.spec.query_line(signature),
                          depth=depth + 1)
        # Children first, so that their names resolve when this function runs (as CaP
        # re-executes the parent once the children exist).
        children = self.new_functions(_body_of(source, name), known, depth + 1)
        result = self.session.run_code(f"{self.spec.name}:{name}", source, export=(name,))
        if result.status != "completed":
            raise self.session.fail_nested(self.spec.name, result)
        return {*children, name}


def _body_of(source: str, name: str) -> str:
    """The body of function `name` in `source` (where its own callees are found)."""
    try:
        tree = parse_python(source)
    except ModelTextError:
        return ""
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == name:
            return "\n".join(ast.unparse(stmt) for stmt in node.body)
    return source
