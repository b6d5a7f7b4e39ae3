"""The stream is shed before tracking: fewer JPEGs while the vision gives way."""

from __future__ import annotations

import asyncio
import itertools

import numpy as np

from wheelarm.clock import LockstepClock
from wheelarm.drivers import Frame
from wheelarm.give_way import GiveWay
from wheelarm.topics import Topic
from wheelarm.web.stream import STREAM_SHED_FACTOR, FrameEncoder

FRAME_S = 1.0 / 30.0


async def _encoded_seqs(give_way: GiveWay, frames_n: int) -> list[int]:
    clock = LockstepClock()
    frames: Topic[Frame] = Topic("frames")
    encoder = FrameEncoder(frames, clock, 80, give_way=give_way)
    encoder.add_viewer()
    seqs: list[int] = []

    async def collect() -> None:
        version = encoder.encoded.version
        while True:
            version, encoded = await encoder.encoded.next(version)
            seqs.append(encoded.seq)

    tasks = [asyncio.create_task(encoder.run()), asyncio.create_task(collect())]
    image = np.zeros((48, 64, 3), np.uint8)
    for _ in range(5):
        await asyncio.sleep(0)  # both waiting for their first frame
    for seq in range(frames_n):
        frames.publish(Frame(seq, seq * FRAME_S, image))
        for _ in range(5):
            await asyncio.sleep(0)  # the encoder and the collector take their turn
    for task in tasks:
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return seqs


async def test_every_frame_is_encoded_while_the_control_loop_keeps_time() -> None:
    assert await _encoded_seqs(GiveWay(0.02), 30) == list(range(30))


async def test_while_the_vision_gives_way_the_stream_sends_fewer_frames() -> None:
    give_way = GiveWay(0.02)
    give_way.interval_s = 0.2  # as after late control cycles
    seqs = await _encoded_seqs(give_way, 60)
    gap_frames = STREAM_SHED_FACTOR * give_way.interval_s / FRAME_S
    assert seqs[0] == 0 and len(seqs) >= 4
    assert all(b - a >= gap_frames - 1e-9 for a, b in itertools.pairwise(seqs))
    assert all(b - a <= gap_frames + 1 for a, b in itertools.pairwise(seqs))
