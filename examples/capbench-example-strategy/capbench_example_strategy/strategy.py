"""`one_shot`: ask the model once, with this package's own prompt, and run the code.

It shows the whole strategy contract (capbench's docs/strategies.md): a class with an
`Options` model, a constructor taking the validated options and the model settings, and
`run(brief, api, llm)`, which sees the instruction and the scene's object names (never the
goal), asks through capbench's session (so every call is limited, traced and priced) and
runs the answer's code in capbench's sandbox against the robot API.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field

from capbench.llm.base import EpisodeLLM, ModelSettings
from capbench.policy.answers import clean_code
from capbench.policy.base import Brief, PolicyResult
from capbench.policy.lmp import API_DOC_FILE, load_prompt, open_session, role_header
from capbench.policy.options import ModelOptions

# The name this package registers (pyproject.toml) and the part of its one prompt: the
# `Role:` line lets capbench's scripted stand-in find this strategy's answerer.
NAME = "one_shot"
PART = "ask"

SYSTEM = """You are {persona}. You write Python that moves a robot arm over a tabletop.
The code may call get_obj_names(), get_obj_pos(name), put_first_on_second(obj, target),
denormalize_xy([u, v]) and say(text); numpy is imported as np.
Answer with one fenced Python block and nothing else.
"""


class OneShotOptions(ModelOptions):
    """`one_shot`'s options: capbench's model options (limits, api_doc, ...) and a persona."""

    persona: str = Field(
        default="a careful robot programmer", min_length=1, max_length=200,
        description="Who the system message says the model is.")

    def label_parts(self) -> list[str]:
        """The run label shows what the model is told: the API description or not, and
        a persona other than the default."""
        default = type(self).model_fields["persona"].default
        return [*super().label_parts(),
                *([] if self.persona == default else [f"persona {self.persona!r}"])]


class OneShot:
    """One call: the scene and instruction in, one program out, run once."""

    Options = OneShotOptions
    # The offline stand-in's answerer of this strategy's prompt (`llm.backend: scripted`).
    standin = "capbench_example_strategy.standin:answer"
    name = NAME

    def __init__(self, options: OneShotOptions, settings: ModelSettings | None) -> None:
        assert settings is not None  # capbench passes settings to a strategy of ModelOptions
        self.options = options
        self.settings = settings
        api_doc = (load_prompt(options.prompt_folder(), API_DOC_FILE, api_doc=True)
                   if options.api_doc else "")
        self.system = (role_header(f"{NAME}/{PART}") + SYSTEM.format(persona=options.persona)
                       + api_doc)

    def run(self, brief: Brief, api: Any, llm: EpisodeLLM | None) -> PolicyResult:
        session = open_session(self.name, llm, self.settings, self.options.time_limit_s,
                               api.namespace())
        messages = [{"role": "system", "content": self.system},
                    {"role": "user", "content": f"objects = {list(brief.objects)}\n"
                                                f"# {brief.instruction}."}]
        answer = session.ask(PART, messages).content or ""
        code = clean_code(answer)
        if not code.strip():
            error = "the answer held no code"
            session.note("sandbox_error", PART, status="code_error", error=error)
            return PolicyResult(status="code_error", code=None, error=error,
                                trace=session.trace)
        return session.policy_result(code, session.run_code(PART, code))
