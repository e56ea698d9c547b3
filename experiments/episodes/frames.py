"""Frames of recorded episodes: captioned, shrunk and encoded as GIFs, and the filming of an episode replayed
from its seed and actions (:func:`film`, run in :mod:`experiments.episodes.play_env`'s child process).

No TensorFlow here, at module level or below: the rendering child imports this module.
"""
from __future__ import annotations

CAPTION_HEIGHT = 14
"""Pixels of the caption strip added above each recorded frame."""


class FrameCheck:
    """The frames an env's ``render()`` returns for one recording, checked and made RGB uint8 arrays of one
    shape (what the GIF writers, imageio and the film strip read).

    Taken as they are: H x W x 3 uint8. Converted: H x W x 4 (the alpha channel dropped), H x W and H x W x 1
    (grey, made RGB), floats in [0, 1] (times 255, rounded). Refused in one line (a UserCodeError naming the
    env's render() and what is wrong): any other shape or dtype, floats outside [0, 1] (or NaN), a frame whose
    shape is not the recording's first frame's.
    """

    def __init__(self, env):
        from blocs.envs import env_label

        self.label = env_label(env)
        self.shape = None

    def __call__(self, frame):
        import numpy as np

        if frame is None:
            self.refuse("None, not a frame (an env rendering rgb_array returns an H x W x 3 array)")
        array = np.asarray(frame)
        if not (array.ndim == 2 or (array.ndim == 3 and array.shape[2] in (1, 3, 4))) or 0 in array.shape:
            self.refuse(f"a frame of shape {array.shape}; a frame is H x W x 3 (RGB), H x W x 4 (RGBA) or H x W "
                        f"(grey)")
        if self.shape is None:
            self.shape = array.shape
        elif array.shape != self.shape:
            self.refuse(f"a frame of shape {array.shape} after frames of shape {self.shape}: every frame of a "
                        f"recording must have one shape")
        if array.dtype.kind == "f":
            low, high = float(array.min()), float(array.max())
            if not 0 <= low <= high <= 1:  # NaN compares False: refused too
                self.refuse(f"a {array.dtype} frame with values in [{low:g}, {high:g}]; float frames must be in "
                            f"[0, 1] (or return uint8 in [0, 255])")
            array = np.rint(array * 255).astype(np.uint8)
        elif array.dtype != np.uint8:
            self.refuse(f"a frame of dtype {array.dtype}; frames must be uint8 in [0, 255] or floats in [0, 1] "
                        f"(convert it with .astype(np.uint8))")
        if array.ndim == 2 or array.shape[2] == 1:
            array = np.repeat(array.reshape(array.shape[0], array.shape[1], 1), 3, axis=2)
        return np.ascontiguousarray(array[:, :, :3])

    def refuse(self, what: str):
        from blocs.errors import UserCodeError

        raise UserCodeError(f"{self.label}: render() returned {what}")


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
    """``frames`` (uint8 arrays of one size) as an animated GIF that loops, at ``fps`` frames per second: each
    frame with a palette of its own (Pillow's adaptive one)."""
    from PIL import Image

    images = [Image.fromarray(frame).convert("P", palette=Image.Palette.ADAPTIVE) for frame in frames]
    return encode_gif(images, fps, own_palettes=True)


def palette_gif_bytes(frames, fps: float) -> bytes:
    """As :func:`gif_bytes`, several times faster: one palette of 256 colours, taken from the first frame
    (an env's scene keeps its colours), mapped onto every frame without dithering."""
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    palette = images[0].quantize(colors=256, method=Image.Quantize.FASTOCTREE)
    indexed = [palette] + [image.quantize(palette=palette, dither=Image.Dither.NONE) for image in images[1:]]
    return encode_gif(indexed, fps, own_palettes=False)


def encode_gif(images, fps: float, own_palettes: bool) -> bytes:
    """The looping GIF of ``images`` (palette images of one size), one GIF frame for each, identical ones too.

    Pillow's own writer (and imageio's, which is Pillow's) merges a frame equal to the one before into it, so
    an episode whose scene stands still would have fewer frames in its GIF than its record says. Here each
    frame after the first is written as the box where it differs from the one before (one pixel when it does
    not), as Pillow writes them, with a palette of its own when ``own_palettes`` (else the first's)."""
    from PIL import GifImagePlugin

    duration = round(1000 / fps)
    header, _ = GifImagePlugin.getheader(images[0], info={"loop": 0, "duration": duration})
    parts = list(header)
    for i, image in enumerate(images):
        box = (0, 0, *image.size) if i == 0 else changed_box(images[i - 1], image)
        part = image.crop(box)
        if own_palettes and i > 0:  # the box's colours only: a smaller palette
            used = sorted(index for _, index in part.getcolors(256))
            part = part.remap_palette(used)
            part.putpalette(part.getpalette()[:3 * len(used)])
        parts += GifImagePlugin.getdata(part, offset=box[:2], duration=duration,
                                        include_color_table=own_palettes and i > 0)
    return b"".join(parts) + b";"


def changed_box(before, after) -> tuple[int, int, int, int]:
    """The smallest box (left, top, right, bottom) holding every pixel where two palette images differ (in
    colour, or in index when they share a palette); the top-left pixel when none does."""
    from PIL import ImageChops

    if before.getpalette() != after.getpalette():
        before, after = before.convert("RGB"), after.convert("RGB")
    return ImageChops.subtract_modulo(after, before).getbbox() or (0, 0, 1, 1)


def shrink_frame(frame, scale: float):
    """:func:`scale_frame`, by a box filter (several times faster) when ``1 / scale`` is a whole number."""
    import numpy as np
    from PIL import Image

    factor = 1 / scale
    if factor == int(factor) and factor > 1:
        return np.asarray(Image.fromarray(np.asarray(frame, dtype=np.uint8)).reduce(int(factor)))
    return scale_frame(frame, scale)


def film(env, render_mode: str, scale: float, seed: int, actions, title: str):
    """Replay ``actions`` from ``env.reset(seed)``: for an env deterministic given its seed this is the episode
    the parent played. The payload says what the replay gave, for the parent to compare: ``return``,
    ``length``, ``ended`` (False when the actions ran out before the episode ended), and ``frames``, the
    number of frames shown. ``human`` shows it; ``rgb_array`` adds ``{"gif": bytes, "width", "height"}``, each
    frame (checked by :class:`FrameCheck`) captioned with ``title``, the step and the return so far."""
    env.reset(seed=seed)
    fps = env.metadata.get("render_fps") or 30
    frames, total, shown, ended, check = [], 0.0, [0], False, FrameCheck(env)

    def shoot(step: int) -> None:
        shown[0] += 1
        if render_mode == "rgb_array":
            frame = shrink_frame(check(env.render()), scale)
            frames.append(caption_frame(frame, f"{title}  step {step}  return {total:g}"))

    shoot(0)
    step = 0
    for step, action in enumerate(actions, start=1):
        _, reward, terminated, truncated, _ = env.step(action.item() if action.ndim == 0 else action)
        total += float(reward)
        shoot(step)
        if terminated or truncated:
            ended = True
            break
    replayed = {"frames": shown[0], "return": total, "length": step, "ended": ended}
    if render_mode != "rgb_array":
        return replayed
    height, width = frames[0].shape[:2]
    return {**replayed, "gif": palette_gif_bytes(frames, fps), "width": width, "height": height}
