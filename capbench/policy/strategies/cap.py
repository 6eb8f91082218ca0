"""`cap`: Code as Policies' hierarchy of language-model programs on the tabletop.

`tabletop_ui` turns the instruction into code that may call, at run time, the LMPs
`parse_obj_name`, `parse_position`, `parse_question` and `transform_shape_pts` (each
writes and runs its own code and returns its `ret_val`), and fgen writes any function
the code calls that nobody defined. Functions fgen writes are shared by every later LMP
of the episode, as CaP's `variable_vars`. In a `capbench chat` session, tabletop_ui's
prompt also holds the session's earlier exchanges after its examples, as CaP's
`maintain_session` appended its past code; a benchmark episode has none. Under
`observation: image` (or `both`), tabletop_ui's query shows the top view (without, or with,
its `objects = [...]` line); the nested LMPs get the context the code passes them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from capbench.core.errors import ConfigError
from capbench.isolation.check import ExecResult
from capbench.llm.base import EpisodeLLM, ModelSettings
from capbench.policy.base import Brief, Exchange, PolicyResult
from capbench.policy.lmp import (
    FewShot,
    FunctionGenerator,
    LMPFailure,
    LMPSpec,
    Session,
    load_prompt,
    open_session,
    role_header,
    scene_context,
)
from capbench.policy.observation import OBJECT_LIST, Observation

if TYPE_CHECKING:
    from capbench.policy.api import RobotAPI

TOP_LMP = "tabletop_ui"
# name -> (include_context, has_return, return_val_name), as in CaP's tabletop configs.
NESTED_LMPS: dict[str, tuple[bool, bool, str]] = {
    "parse_obj_name": (True, True, "ret_val"),
    "parse_position": (False, True, "ret_val"),
    "parse_question": (True, True, "ret_val"),
    "transform_shape_pts": (False, True, "new_shape_pts"),
}
FGEN = "fgen"
PROMPT_FILES = (TOP_LMP, *NESTED_LMPS, FGEN)


@dataclass(frozen=True)
class CapPrompts:
    """The LMP specs and system messages read from `prompts/cap/`.

    `systems` maps every LMP to None when the folder has no system file: CaP's own
    prompts had none, and each LMP is then sent as its prompt alone, as CaP sent it
    (docs/config.md).
    """

    specs: dict[str, LMPSpec]
    systems: dict[str, str | None]

    @classmethod
    def load(cls, prompt_dir: Path, *, api_doc: bool = False,
             fewshot: FewShot = "script") -> CapPrompts:
        """`api_doc` adds the robot API description to every system message (CaP had
        none); `fewshot` is how the examples are sent (see `LMPSpec.messages`)."""
        system_file = "cap/system.txt" if fewshot == "script" else "cap/system_turns.txt"
        text = {name: load_prompt(prompt_dir, f"cap/{name}.txt", api_doc=api_doc)
                for name in PROMPT_FILES}
        specs = {TOP_LMP: LMPSpec(TOP_LMP, text[TOP_LMP], include_context=True,
                                  has_return=False, fewshot=fewshot)}
        for name, (context, returns, ret_name) in NESTED_LMPS.items():
            specs[name] = LMPSpec(name, text[name], include_context=context,
                                  has_return=returns, return_val_name=ret_name,
                                  fewshot=fewshot)
        specs[FGEN] = LMPSpec(FGEN, text[FGEN], include_context=False, has_return=False,
                              query_prefix="# define function: ",
                              stops=("# define function:", "objects = ["), fewshot=fewshot)
        if not (prompt_dir / system_file).is_file():
            if (prompt_dir / "cap/system.txt").is_file():
                raise ConfigError(
                    f"strategy.options.fewshot is {fewshot!r}, which reads its system "
                    f"message from {prompt_dir / system_file}, but the folder has only "
                    "cap/system.txt (the message for `fewshot: script`): add "
                    f"{system_file} (it says the examples come as turns) or set "
                    "strategy.options.fewshot: script")
            if api_doc:
                raise ConfigError(
                    f"strategy.options.api_doc is on, but {prompt_dir / system_file} is "
                    "missing: the robot API description goes into that system message; add "
                    "the file (with an `@api_doc` line) or set strategy.options.api_doc: false")
            return cls(specs=specs, systems=dict.fromkeys(PROMPT_FILES))
        template = load_prompt(prompt_dir, system_file, api_doc=api_doc)
        systems: dict[str, str | None] = {
            name: role_header(f"cap/{name}") + template.replace("{name}", name)
            for name in PROMPT_FILES}
        return cls(specs=specs, systems=systems)


@dataclass
class _Hierarchy:
    """One episode's LMPs: the robot API, the nested LMP callables and fgen's functions.

    fgen's functions live in the code process; the worker keeps their names.
    """

    prompts: CapPrompts
    session: Session
    fgen: FunctionGenerator
    shown: Callable[[dict[str, Any], str], dict[str, Any]]
    functions: set[str] = field(default_factory=set)

    def known(self) -> set[str]:
        return {*self.session.code.functions, *self.functions}

    def write(self, name: str, query: str, context: str, history: str = "") -> str:
        """Ask LMP `name` for code, then let fgen define what that code lacks."""
        spec = self.prompts.specs[name]
        messages = spec.messages(self.prompts.systems[name], query, context, history)
        if name == TOP_LMP:
            messages[-1] = self.shown(messages[-1], spec.ask(query, context))
        answer = self.session.ask(name, messages).content or ""
        code = spec.code_from(answer, query, context)
        self.functions |= self.fgen.new_functions(code, self.known())
        return f"{context}\n{code}" if spec.include_context and context else code


@dataclass(frozen=True)
class _NestedLMP:
    """An LMP as generated code sees it: `parse_obj_name('the blocks', context)` etc."""

    hierarchy: _Hierarchy
    name: str

    def __call__(self, query: Any, context: Any = "", **kwargs: Any) -> Any:
        spec = self.hierarchy.prompts.specs[self.name]
        session = self.hierarchy.session
        code = self.hierarchy.write(self.name, str(query), str(context))
        returns = (spec.return_val_name,) if spec.has_return else ()
        result = session.run_code(self.name, code, variables=kwargs, returns=returns)
        if result.status != "completed":
            raise session.fail_nested(self.name, result)
        if spec.has_return:
            if spec.return_val_name not in result.values:
                missing = ExecResult(status="code_error",
                                     error=f"its code did not set {spec.return_val_name}")
                raise session.fail_nested(self.name, missing)
            return result.values[spec.return_val_name]
        return None


def session_text(history: tuple[Exchange, ...]) -> str:
    """Earlier exchanges in the few-shot format: scene, `# instruction.`, code."""
    return "\n".join(f"{ex.scene_lines()}\n# {ex.instruction}.\n{ex.code_text()}"
                     for ex in history)


@dataclass(frozen=True)
class CapStrategy:
    """CaP's few-shot LMP hierarchy, adapted to chat models."""

    settings: ModelSettings
    prompts: CapPrompts
    fgen_depth: int
    time_limit_s: float | None
    fgen_max_functions: int | None = None
    name: str = "cap"
    history: tuple[Exchange, ...] = ()
    observation: Observation = OBJECT_LIST

    def run(self, brief: Brief, api: RobotAPI, llm: EpisodeLLM | None) -> PolicyResult:
        namespace = api.namespace()
        session = open_session(self.name, llm, self.settings, self.time_limit_s, namespace)
        fgen = FunctionGenerator(self.prompts.specs[FGEN], self.prompts.systems[FGEN],
                                 session, self.fgen_depth, self.fgen_max_functions)
        hierarchy = _Hierarchy(self.prompts, session, fgen,
                               lambda message, ask: self.observation.show(message, api, ask=ask))
        session.code.functions.update({name: _NestedLMP(hierarchy, name) for name in NESTED_LMPS})
        context = scene_context(namespace) if self.observation.lists_objects else ""
        try:
            code = hierarchy.write(TOP_LMP, brief.instruction, context,
                                   session_text(self.history))
        except LMPFailure as failure:
            session.note("note", TOP_LMP, outcome="fgen failed before the program ran")
            return PolicyResult(status=failure.status, code=None, error=str(failure),
                                trace=session.trace)
        result = session.run_code(TOP_LMP, code)
        return session.policy_result(code, result)
