"""The image of the ``vlm`` annotator: the front-3 view, front_left | front | front_right
stitched left to right into one JPEG."""

from __future__ import annotations

import io
from collections.abc import Mapping

from PIL import Image

from silog.logformat.clips import FRONT_CAMERAS

JPEG_QUALITY = 85


def stitch_front3(front_images: Mapping[str, bytes], max_width: int = 1536) -> bytes:
    """front_left | front | front_right as one JPEG at the smallest common height, scaled down
    to at most ``max_width``. Missing cameras are skipped; none at all gives ``b""``.

    Raises ValueError for a camera whose bytes are not a decodable image.
    """
    opened = [
        (slug, _open_image(slug, front_images[slug]))
        for slug in FRONT_CAMERAS
        if front_images.get(slug)
    ]
    if not opened:
        return b""
    height = min(image.height for _, image in opened)
    widths = [image.width * height / image.height for _, image in opened]
    total = sum(widths)
    target = min(max(1, round(total)), max_width)
    scale = target / total
    out_height = max(1, round(height * scale))
    # Cumulative rounding: the slices add up to exactly ``target`` pixels.
    cumulative, edges = 0.0, [0]
    for width in widths:
        cumulative += width
        edges.append(round(cumulative * scale))
    canvas = Image.new("RGB", (target, out_height))
    for (slug, image), left, right in zip(opened, edges, edges[1:], strict=False):
        canvas.paste(_fit(slug, image, (max(1, right - left), out_height)), (left, 0))
    buffer = io.BytesIO()
    canvas.save(buffer, "JPEG", quality=JPEG_QUALITY)
    return buffer.getvalue()


def _open_image(slug: str, data: bytes) -> Image.Image:
    try:
        return Image.open(io.BytesIO(data))
    except OSError as exc:  # PIL.UnidentifiedImageError is an OSError
        raise ValueError(f"camera {slug}: not a decodable image ({exc})") from None


def _fit(slug: str, image: Image.Image, size: tuple[int, int]) -> Image.Image:
    # draft() lets the JPEG decoder skip detail it would throw away (1/2, 1/4, 1/8 scale):
    # full-size WOD frames are several times wider than the stitched view needs.
    try:
        image.draft("RGB", size)
        rgb = image.convert("RGB")
    except OSError as exc:  # truncated or corrupt data only shows up on decode
        raise ValueError(f"camera {slug}: not a decodable image ({exc})") from None
    return rgb if rgb.size == size else rgb.resize(size, Image.Resampling.LANCZOS)
