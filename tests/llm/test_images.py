"""Images in requests: the bytes reach the provider and nowhere else.

A cassette keys on the image's sha256 and keeps no bytes (and a strict replay of the same
picture matches, of another misses), a trace keeps the digest and size, the token
estimate counts an image by its pixels, the gateway's socket carries it whole, and an
error that quotes an image back has its base64 text cut.
"""

from __future__ import annotations

import base64
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from capbench.core.errors import ReplayMissError
from capbench.llm.base import CallKey, CallLog, LLMRequest, LLMResponse
from capbench.llm.cassette import RecordingBackend, ReplayBackend, cassette_key
from capbench.llm.content import (
    image_part,
    image_tokens,
    images,
    message_text,
    png_size,
    text_part,
    without_image_bytes,
)
from capbench.llm.gateway_socket import GatewayClient, GatewayServer
from capbench.llm.pricing import estimate_tokens
from capbench.llm.secrets import redact
from capbench.policy.base import llm_call_event
from capbench.sim.png import encode_png

KEY = CallKey("seen/pick_place/0", 0)


class Answering:
    """A backend that answers every request alike."""

    name = "answering"

    def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
        return LLMResponse(content="say('ok')", model="vision-1")


def picture(value: int, size: int = 64) -> bytes:
    """A noisy picture (so that its PNG is not tiny), different for each `value`."""
    rng = np.random.default_rng(value)
    return encode_png(rng.integers(0, 256, (size, size, 3), dtype=np.uint8))


def request_with(png: bytes) -> LLMRequest:
    content = [text_part("The table:"), image_part(png), text_part("# Stack the blocks.")]
    return LLMRequest(model="openai/vision", messages=[
        {"role": "system", "content": "Role: cot/cot\nWrite code."},
        {"role": "user", "content": content}])


def test_our_png_is_a_png_any_decoder_reads_back_pixel_for_pixel() -> None:
    import io

    from PIL import Image

    pixels = np.random.default_rng(1).integers(0, 256, (30, 50, 3), dtype=np.uint8)
    png = encode_png(pixels)
    assert png_size(png) == (50, 30)
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), pixels)
    assert png_size(b"GIF89a" + bytes(30)) is None


def test_the_cassette_keys_on_the_image_hash_and_keeps_no_bytes(tmp_path: Path) -> None:
    png = picture(1)
    cassette = tmp_path / "calls.jsonl"
    RecordingBackend(Answering(), cassette).complete(request_with(png), KEY)
    text = cassette.read_text()
    assert base64.b64encode(png).decode()[:40] not in text and "base64" not in text
    entry = json.loads(text)
    kept = entry["request"]["messages"][1]["content"][1]["image_url"]
    assert kept == {"sha256": hashlib.sha256(png).hexdigest(), "bytes": len(png)}
    # the same picture, rendered again, is the same key; another picture is another
    assert cassette_key(request_with(picture(1)), KEY) == entry["key"]
    assert cassette_key(request_with(picture(2)), KEY) != entry["key"]

    replay = ReplayBackend(cassette)
    assert replay.complete(request_with(picture(1)), KEY).replayed
    with pytest.raises(ReplayMissError) as missed:
        replay.complete(request_with(picture(2)), KEY)
    message = str(missed.value)
    assert "messages[1].content" in message and "sha256" in message
    assert "base64" not in message


def test_the_key_without_images_is_what_it_was() -> None:
    """Cassettes recorded before images keep matching: a text request's keyed form has
    nothing of the image machinery in it."""
    plain = LLMRequest(model="m", messages=[{"role": "user", "content": "hi"}])
    assert without_image_bytes(plain.model_dump(mode="json")) == plain.model_dump(mode="json")


def test_a_trace_keeps_the_digest_and_size_of_an_image() -> None:
    png = picture(3)
    response = LLMResponse(content="ok", model="m")
    event = llm_call_event(CallLog("cot", request_with(png), response))
    dumped = json.dumps(event.detail)
    assert "base64" not in dumped
    part = event.detail["messages"][1]["content"][1]
    assert part == {"type": "image_url",
                    "image_url": {"sha256": hashlib.sha256(png).hexdigest(), "bytes": len(png)}}
    assert message_text(event.detail["messages"][1]) == "The table:\n# Stack the blocks."


@pytest.mark.parametrize(("size", "tokens"), [
    ((512, 512), 255), ((256, 256), 255), ((1024, 1024), 765), ((2048, 4096), 1105),
    ((513, 100), 425), (None, 765)])
def test_image_tokens_follow_openais_high_detail_count(size: tuple[int, int] | None,
                                                       tokens: int) -> None:
    """OpenAI's published examples (1024 x 1024: 765; 2048 x 4096: 1105) and the tiles."""
    assert image_tokens(size) == tokens


def test_the_estimate_counts_an_image_by_its_pixels_not_its_base64() -> None:
    big = picture(4, size=512)  # noise: a long base64 text
    request = request_with(big)
    base64_chars = len(base64.b64encode(big))
    assert base64_chars > 300_000
    text_only = estimate_tokens([without_image_bytes(request.messages), None])
    assert estimate_tokens([request.messages, None]) == text_only + 255


@pytest.mark.slow  # importing litellm: 5 s on an idle machine, 38 s on a loaded one
def test_litellm_counts_the_same_tokens_for_an_image() -> None:
    from capbench.llm.litellm_backend import import_litellm

    litellm = import_litellm()
    request = request_with(picture(5, size=512))
    texts = [{"role": m["role"], "content": message_text(m)} for m in request.messages]
    with_image = litellm.token_counter(model="openai/gpt-4o", messages=request.messages)
    without = litellm.token_counter(model="openai/gpt-4o", messages=texts)
    assert with_image - without == pytest.approx(255, abs=5)


def test_the_gateway_socket_carries_the_image_whole() -> None:
    seen: list[bytes] = []

    class Looking(Answering):
        def complete(self, request: LLMRequest, key: CallKey) -> LLMResponse:
            seen.extend(images(request.messages))
            return super().complete(request, key)

    png = picture(6, size=256)
    server = GatewayServer(Looking())
    try:
        GatewayClient(server.address).complete(request_with(png), KEY)
    finally:
        server.close()
    assert seen == [png]


def test_an_error_that_quotes_an_image_back_has_its_base64_cut() -> None:
    url = image_part(picture(7))["image_url"]["url"]
    said = redact(f"HTTP 400: invalid image {url!r} in messages[1]")
    assert "data:image/png;base64,[" in said and "characters left out]" in said
    assert url[30:80] not in said
