"""Before/after pictures of an episode, re-rendered from its record.

A record keeps the initial scene and the final poses, not images, so pictures cost
nothing during a run. `SimImager` rebuilds the scene in one simulator, reused for
every episode of a report (building a PyBullet world is the slow part), and draws
`capbench.report.media.picture`: the labelled top view beside the front view.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from capbench.core.errors import CapbenchError
from capbench.report.media import picture, png_bytes
from capbench.results.record import EpisodeRecord

if TYPE_CHECKING:
    from capbench.sim import TabletopEnv


@dataclass(frozen=True)
class EpisodeImages:
    """PNG bytes of the scene at reset and in the recorded final state (None if unrecorded)."""

    before: bytes
    after: bytes | None


class Imager(Protocol):
    """Anything that can picture an episode; tests pass a fake."""

    def images(self, record: EpisodeRecord) -> EpisodeImages: ...


class SimImager:
    """Renders pictures with `capbench.sim.TabletopEnv`, created on first use."""

    def __init__(self, image_size: int = 480) -> None:
        self.image_size = image_size
        self._env: TabletopEnv | None = None

    def _environment(self) -> TabletopEnv:
        if self._env is None:
            try:
                from capbench.sim import TabletopEnv
            except ImportError as exc:
                raise CapbenchError(
                    f"rendering episode images needs the simulator ({exc}); "
                    "pass --no-images to skip them"
                ) from None
            self._env = TabletopEnv(image_size=self.image_size)
        return self._env

    def images(self, record: EpisodeRecord) -> EpisodeImages:
        env = self._environment()
        env.reset(record.scene_spec())
        start = record.start_scene_state()
        if start is not None:
            env.set_state(start)
        before = png_bytes(picture(env, record.instruction))
        state = record.scene_state()
        if state is None:
            return EpisodeImages(before=before, after=None)
        env.set_state(state)
        return EpisodeImages(before=before, after=png_bytes(picture(env, record.instruction)))

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None
