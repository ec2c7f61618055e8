"""Episode videos: ``rgb_array`` frames of a scenario under a policy, with the error and μ
curves drawn beside them, written as GIF (pillow) or MP4 (imageio-ffmpeg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import policies
from ..env import parallel_env


def render_episode(scenario: str, policy: str, out: str | Path, seed: int = 0, steps: int = 300, every: int = 3,
                   progress: bool = False) -> Path:
    """Roll out ``policy`` on ``scenario`` for ``steps`` steps and save every ``every``-th frame
    (``.gif``, ``.png`` as an animated PNG, or ``.mp4``); ``progress``: a bar on stderr."""
    import imageio.v2 as imageio
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name, _, ckpt = policy.partition("=")
    env = parallel_env(scenario, render_mode="rgb_array", max_cycles=steps)
    pol = policies.make(name, env, **({"path": ckpt} if ckpt else {}))
    obs, _ = env.reset(seed=seed)
    pol.reset(seed)
    frames, errors, mus = [], [], []
    k = 0
    from tqdm import tqdm

    bar = tqdm(total=steps, desc="render", disable=not progress, file=__import__("sys").stderr)
    while env.agents:
        obs, _, _, _, infos = env.step(pol(obs))
        bar.update()
        errors.append(np.mean([i["tracking_error"] for i in infos.values()]))
        mus.append(np.mean([i["manipulability"] for i in infos.values()]))
        if k % every == 0:
            frames.append(_compose(env.render(), errors, mus, env.scenario.dt, steps, plt))
        k += 1
    bar.close()
    env.close()
    out = Path(out)
    if out.suffix == ".mp4":
        imageio.mimsave(out, frames, fps=max(1, round(1 / (env.scenario.dt * every))))
    else:
        imageio.mimsave(out, frames, duration=env.scenario.dt * every * 1000, loop=0)
    return out


def error_axis(ax, t, errors) -> None:
    """The tracking error against time: a log axis where it spans more than a decade, labelled at
    decades only (minor labels overlap), a linear one otherwise."""
    from matplotlib.ticker import NullFormatter

    err = np.maximum(errors, 1e-9)
    ax.plot(t, err)
    if err.max() > 10 * err.min():
        ax.set_yscale("log")
        ax.yaxis.set_minor_formatter(NullFormatter())


#: the smallest chart panel [px] (height, width) whose axes, labels and ticks a layout fits; a
#: smaller frame gets its panel drawn at this size and scaled down to the frame's
MIN_PANEL = (150, 200)


def _compose(frame: np.ndarray, errors, mus, dt, steps, plt) -> np.ndarray:
    h, w, _ = frame.shape
    ph, pw = max(h, MIN_PANEL[0]), max(w, MIN_PANEL[1])
    fig, (a, b) = plt.subplots(2, 1, figsize=(pw / 100, ph / 100), dpi=100)
    t = np.arange(1, len(errors) + 1) * dt
    error_axis(a, t, errors)
    a.set_xlim(0, steps * dt)
    a.set_ylabel("error [m]", fontsize=7)
    b.plot(t, mus)
    b.set_xlim(0, steps * dt)
    b.set_ylabel("μ", fontsize=7)
    b.set_xlabel("time [s]", fontsize=7)
    for ax in (a, b):
        ax.tick_params(which="both", labelsize=6)
    fig.tight_layout()
    fig.canvas.draw()
    plot = np.asarray(fig.canvas.buffer_rgba())[:, :, :3]
    plt.close(fig)
    plot = plot[:ph, :pw]
    if plot.shape[:2] != (ph, pw):
        pad = np.full((ph, pw, 3), 255, dtype=np.uint8)
        pad[: plot.shape[0], : plot.shape[1]] = plot
        plot = pad
    if (ph, pw) != (h, w):  # a frame too small for the chart: its panel scaled down (nearest pixel)
        plot = plot[np.arange(h) * ph // h][:, np.arange(w) * pw // w]
    return np.concatenate([frame, plot], axis=1)
