"""App. E: a target episode of the agent beside the source rendering of its decoded states.

The agent acts in the target env; its decoder maps the target states it visits to source
states, which the source simulator can show (`cdpc.envs.simulate.set_state`). Seen side by
side, the two make the learned correspondence visible: a decoder that kept the task's
meaning moves the source arm as the target arm moves, towards the same goal.

`record_episode` runs one evaluation episode (reset seed `EVALUATION_SEED + episode`, as
`cdpc.evaluate` does, so its return is that episode's in the evaluation stage) with frames of
both envs; `write_gif` writes the pair of frame sequences as one small animated GIF.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from cdpc.envs import make_env
from cdpc.envs.simulate import set_state
from cdpc.evaluate import EVALUATION_SEED
from cdpc.io import atomic_path


@dataclass(frozen=True)
class RecordedEpisode:
    target_frames: list[np.ndarray]  # [H, W, 3] each, the target env after each step (and at reset)
    source_frames: list[np.ndarray]  # the source env set to each decoded state
    target_states: np.ndarray  # [T+1, d_tar]
    decoded_states: np.ndarray  # [T+1, d_src]
    true_return: float  # the target env's undiscounted return


def _center(frame: np.ndarray, keep: float) -> np.ndarray:
    """The middle `keep` share of a frame each way: MuJoCo's default cameras show the arm small."""
    height, width = frame.shape[:2]
    top, left = int(height * (1 - keep) / 2), int(width * (1 - keep) / 2)
    return np.ascontiguousarray(frame[top:height - top, left:width - left])


def record_episode(agent, decoder, target_id: str, source_id: str, episode: int = 0, size: int = 320,
                   keep: float = 0.6, max_episode_steps: int = 0) -> RecordedEpisode:
    """One evaluation episode of `agent` with the target's frames and the decoded source frames
    (rendered at `size` pixels, the middle `keep` of each kept)."""
    kwargs = {"max_episode_steps": max_episode_steps} if max_episode_steps else {}
    target = make_env(target_id, render_mode="rgb_array", width=size, height=size, **kwargs)
    source = make_env(source_id, render_mode="rgb_array", width=size, height=size)
    try:
        observation, _ = target.reset(seed=EVALUATION_SEED + episode)
        source.reset(seed=0)
        agent.reset(EVALUATION_SEED + episode)
        states, frames, total = [observation], [_center(target.render(), keep)], 0.0
        while True:
            observation, reward, terminated, truncated, _ = target.step(agent(observation))
            states.append(observation)
            frames.append(_center(target.render(), keep))
            total += float(reward)
            if terminated or truncated:
                break
        with torch.no_grad():
            decoded = decoder.eval()(torch.as_tensor(np.stack(states)[None], dtype=torch.float32))[0].numpy()
        source_frames = []
        for state in decoded:
            set_state(source.unwrapped, state)
            source_frames.append(_center(source.render(), keep))
    finally:
        target.close()
        source.close()
    return RecordedEpisode(frames, source_frames, np.stack(states), decoded, total)


def write_gif(left: list[np.ndarray], right: list[np.ndarray], path: str | Path, labels: tuple[str, str],
              fps: int = 10) -> Path:
    """The two frame sequences side by side, each under its label, as a looping GIF at `path`."""
    if len(left) != len(right) or not left:
        raise ValueError(f"expected two equally long, non-empty frame sequences, got {len(left)} and {len(right)}")
    images = []
    for step, pair in enumerate(zip(left, right)):
        frame = Image.fromarray(np.concatenate(pair, axis=1))
        banner = Image.new("RGB", (frame.width, 22), "white")
        draw = ImageDraw.Draw(banner)
        for index, label in enumerate(labels):
            draw.text((6 + index * frame.width // 2, 5), label, fill="black")
        draw.text((frame.width - 60, 5), f"t = {step}", fill="#555555")
        canvas = Image.new("RGB", (frame.width, frame.height + banner.height), "white")
        canvas.paste(banner, (0, 0))
        canvas.paste(frame, (0, banner.height))
        images.append(canvas.quantize(colors=128))  # a small file: few colours are drawn
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as partial:
        images[0].save(partial, format="GIF", save_all=True, append_images=images[1:], duration=1000 // fps, loop=0)
    return path
