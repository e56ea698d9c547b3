"""Frames of recorded episodes: captioned, shrunk and encoded as GIFs, and the filming of an episode replayed
from its seed and actions (:func:`film`, run in :mod:`experiments.episodes.play_env`'s child process).

No TensorFlow here, at module level or below: the rendering child imports this module.
"""
from __future__ import annotations

CAPTION_HEIGHT = 14
"""Pixels of the caption strip added above each recorded frame."""


def scale_frame(frame, scale: float):
    """An ``rgb_array`` frame resized by ``scale`` (bilinear), as a uint8 array; unchanged for scale 1."""
    import numpy as np

    frame = np.asarray(frame, dtype=np.uint8)
    if scale == 1:
        return frame
    from PIL import Image

    image = Image.fromarray(frame)
    size = (max(1, round(image.width * scale)), max(1, round(image.height * scale)))
    return np.asarray(image.resize(size, Image.BILINEAR))


def caption_frame(frame, caption: str):
    """``frame`` under a white strip holding ``caption``, with even sides (H.264 in yuv420p refuses odd ones)."""
    import numpy as np
    from PIL import Image, ImageDraw

    image = Image.fromarray(np.asarray(frame, dtype=np.uint8))
    width, height = image.width + image.width % 2, image.height + CAPTION_HEIGHT
    canvas = Image.new("RGB", (width, height + height % 2), (255, 255, 255))
    canvas.paste(image, (0, CAPTION_HEIGHT))
    ImageDraw.Draw(canvas).text((3, 1), caption, fill=(0, 0, 0))
    return np.asarray(canvas)


def gif_bytes(frames, fps: float) -> bytes:
    """``frames`` (uint8 arrays of one size) as an animated GIF that loops, at ``fps`` frames per second."""
    import imageio.v3 as iio
    import numpy as np

    return iio.imwrite("<bytes>", np.stack(frames), extension=".gif", duration=round(1000 / fps), loop=0)


def palette_gif_bytes(frames, fps: float) -> bytes:
    """As :func:`gif_bytes`, several times faster: one palette of 256 colours, taken from the first frame
    (an env's scene keeps its colours), mapped onto every frame without dithering."""
    import io

    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    palette = images[0].quantize(colors=256, method=Image.Quantize.FASTOCTREE)
    indexed = [palette] + [image.quantize(palette=palette, dither=Image.Dither.NONE) for image in images[1:]]
    buffer = io.BytesIO()
    indexed[0].save(buffer, format="GIF", save_all=True, append_images=indexed[1:], duration=round(1000 / fps),
                    loop=0)
    return buffer.getvalue()


def shrink_frame(frame, scale: float):
    """:func:`scale_frame`, by a box filter (several times faster) when ``1 / scale`` is a whole number."""
    import numpy as np
    from PIL import Image

    factor = 1 / scale
    if factor == int(factor) and factor > 1:
        return np.asarray(Image.fromarray(np.asarray(frame, dtype=np.uint8)).reduce(int(factor)))
    return scale_frame(frame, scale)


def film(env, render_mode: str, scale: float, seed: int, actions, title: str):
    """Replay ``actions`` from ``env.reset(seed)``: the env is deterministic given its seed, so this is the
    episode the parent played. ``human`` shows it and returns ``{"frames"}``; ``rgb_array`` returns ``{"gif":
    bytes, "width", "height", "frames"}``, each frame captioned with ``title``, the step and the return so far."""
    env.reset(seed=seed)
    fps = env.metadata.get("render_fps") or 30
    frames, total, shown = [], 0.0, [0]

    def shoot(step: int) -> None:
        shown[0] += 1
        if render_mode == "rgb_array":
            frames.append(caption_frame(shrink_frame(env.render(), scale), f"{title}  step {step}  return {total:g}"))

    shoot(0)
    for step, action in enumerate(actions, start=1):
        _, reward, terminated, truncated, _ = env.step(action.item() if action.ndim == 0 else action)
        total += float(reward)
        shoot(step)
        if terminated or truncated:
            break
    if render_mode != "rgb_array":
        return {"frames": shown[0]}
    height, width = frames[0].shape[:2]
    return {"gif": palette_gif_bytes(frames, fps), "width": width, "height": height, "frames": len(frames)}
