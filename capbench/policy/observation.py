"""What a strategy shows its model of the scene: the object list, the top view, or both.

`objects` is CaP's format, an `objects = [...]` line in the query. `image` shows the top
camera's picture instead, as an image part of the query message (OpenAI's chat format,
which litellm speaks for every provider), after a short note on how the picture is
oriented (`prompts/common/observation.txt`); `both` shows the picture and the line. The
picture is rendered once the episode's scene has settled, so under `image` and `both` the
first model call waits for the reset it otherwise overlaps (docs/observation.md).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from capbench.llm.content import image_part, text_part

if TYPE_CHECKING:
    from capbench.policy.api import RobotAPI

ObservationMode = Literal["objects", "image", "both"]
OBSERVATION_MODES: tuple[ObservationMode, ...] = ("objects", "image", "both")
NOTE_FILE = "common/observation.txt"
DEFAULT_IMAGE_PX = 512


@dataclass(frozen=True)
class Observation:
    """How the scene reaches the model; `note` is the picture's description, read from
    the prompt folder by `with_note`."""

    mode: ObservationMode = "objects"
    image_px: int = DEFAULT_IMAGE_PX
    note: str = ""

    @property
    def lists_objects(self) -> bool:
        return self.mode != "image"

    @property
    def shows_image(self) -> bool:
        return self.mode != "objects"

    def with_note(self, prompt_dir: Path) -> Observation:
        """This observation with its note loaded from `prompt_dir`, when it shows the
        picture (a missing file names the path to create)."""
        if not self.shows_image:
            return self
        from capbench.policy.lmp import load_prompt  # the LMP machinery, only when built

        return replace(self, note=load_prompt(prompt_dir, NOTE_FILE, api_doc=False).strip())

    def show(self, message: dict[str, Any], api: RobotAPI, *,
             ask: str | None = None) -> dict[str, Any]:
        """The user `message` (text content) as the model is shown it: under `image` and
        `both`, the note and the top view come before its text, or before its last lines
        `ask` (the query, after a few-shot script) when it ends with them."""
        if not self.shows_image:
            return message
        text = str(message["content"])
        head, tail = (text[:-len(ask)], ask) if ask and text.endswith(ask) else ("", text)
        parts = [text_part(head)] if head.strip() else []
        parts += [text_part(self.note), image_part(api.top_view_png(self.image_px)),
                  text_part(tail)]
        return {**message, "content": parts}

    def label(self) -> str | None:
        """What a run label adds for this observation (None for CaP's object list)."""
        return {"objects": None, "image": "image", "both": "image + objects"}[self.mode]


# CaP's object list, no picture: what every strategy shows unless a config says otherwise.
OBJECT_LIST = Observation()
