"""Reading target images and writing renders, through OpenImageIO.

adelta compares a shader's ``fragColor.rgb`` with a target image directly,
so every image enters the program as one thing: an ``H x W x 3`` float32
array, top row first, with 8- and 16-bit files mapped to [0, 1] as stored
(display-referred sRGB values, no linearisation), greyscale expanded to RGB
and alpha composited over white; a resize to another aspect ratio is refused
unless asked for (``resample``), and every conversion that changes what the
file holds is reported as one line naming the file (``report``), so a target
is never converted silently.  Anything wrong with an input file, from a
missing file to a truncated one, is reported as a ``FileError`` naming the
file, never as an OpenImageIO message without context or a traceback.

Writing picks the format from the extension (``.png``, ``.jpg``/``.jpeg``,
``.tif``/``.tiff``, ``.exr``, ``.npy``) and goes through ``atomic.py``, so a
failed or interrupted write leaves no partial file.

OpenImageIO's Python API reports failure by return value, not by raising:
``ImageInput.open`` returns None with the reason in ``oiio.geterror()``;
``read_image`` returns None with the reason in ``ImageInput.geterror()``;
and some readers (JPEG) return data for a truncated file and leave only a
warning in ``geterror()``.  All three are checked here.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from adelta.diagnostics import FileError
from adelta.io.atomic import atomic_path

PathLike = str | os.PathLike

DEFAULT_MAX_PIXELS = 64_000_000

WRITE_FORMATS = {
    ".png": "PNG, 8-bit",
    ".jpg": "JPEG, 8-bit",
    ".jpeg": "JPEG, 8-bit",
    ".tif": "TIFF, 16-bit",
    ".tiff": "TIFF, 16-bit",
    ".exr": "OpenEXR, float32",
    ".npy": "numpy float32 H x W x 3",
}

JPEG_QUALITY = 95

# Filters for ImageBufAlgo.resize; sizes in destination pixels (OIIO's
# recommended widths for each filter).
SHRINK_FILTER = "lanczos3"
ENLARGE_FILTER = "blackman-harris"


def _oiio_message(text: str) -> str:
    """OpenImageIO's error text, one line, with repeated lines dropped."""
    lines: list[str] = []
    for line in text.splitlines():
        line = line.strip()
        if line and line not in lines:
            lines.append(line)
    return "; ".join(lines) or "unknown error"


def _check_readable_file(path: Path) -> None:
    if not path.exists():
        raise FileError(str(path), "no such file")
    if path.is_dir():
        raise FileError(str(path), "is a directory, not an image file")
    try:
        size = path.stat().st_size
        with open(path, "rb"):
            pass
    except PermissionError:
        raise FileError(str(path), "permission denied") from None
    except OSError as exc:
        raise FileError(str(path), f"cannot read: {exc.strerror or exc}") from None
    if size == 0:
        raise FileError(str(path), "the file is empty")


def _check_pixel_count(path: Path, width: int, height: int, max_pixels: int) -> None:
    if width <= 0 or height <= 0:
        raise FileError(str(path), f"the image has no pixels ({width}x{height})")
    if width * height > max_pixels:
        raise FileError(str(path), f"the image is {width}x{height} = {width * height:,} pixels, "
                                   f"over the budget of {max_pixels:,} pixels")


def _read_npy(path: Path, max_pixels: int) -> np.ndarray:
    """An ``.npy`` array as ``write_image`` writes it: float, H x W x 3 or
    H x W (grey)."""
    try:
        data = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise FileError(str(path), f"not a readable .npy array: {exc}") from None
    if data.ndim == 2:
        data = data[:, :, None]
    if data.ndim != 3 or data.shape[2] not in (1, 3):
        raise FileError(str(path), f"a .npy image must have shape HxW or HxWx3; got {data.shape}")
    if not np.issubdtype(data.dtype, np.floating):
        raise FileError(str(path), f"a .npy image must hold floating-point values; got dtype {data.dtype}")
    _check_pixel_count(path, data.shape[1], data.shape[0], max_pixels)
    return data.astype(np.float32)


def _read_oiio(path: Path, max_pixels: int, notes: list[str]) -> tuple[np.ndarray, int, bool, bool]:
    """Pixels as float32 H x W x C, the alpha channel's index (-1 if none),
    whether colour is unassociated with alpha, and whether the file stores
    integers; what was converted besides is added to ``notes``."""
    # Ask for alpha as stored: PNG (and some TIFFs) keep colour unassociated,
    # and OIIO would otherwise premultiply on read.  Readers that honour the hint set the same attribute in the
    # spec they return; EXR ignores it because its colour is premultiplied.
    config = oiio.ImageSpec()
    config.attribute("oiio:UnassociatedAlpha", 1)
    oiio.geterror()  # clear any stale message
    inp = oiio.ImageInput.open(str(path), config)
    if inp is None:
        raise FileError(str(path), f"cannot read as an image: {_oiio_message(oiio.geterror())}")
    try:
        spec = inp.spec()
        if spec.depth > 1:
            raise FileError(str(path), "volume (3D) images are not supported")
        _check_pixel_count(path, spec.width, spec.height, max_pixels)
        inp.geterror()
        pixels = inp.read_image(oiio.FLOAT)
        problem = inp.geterror()
        if pixels is None or problem:
            raise FileError(str(path), "the file is truncated or corrupt: "
                                       f"{_oiio_message(problem or oiio.geterror())}")
        orientation = spec.get_int_attribute("Orientation", 1)
        unassociated = spec.get_int_attribute("oiio:UnassociatedAlpha", 0) == 1
        integer = spec.format.basetype not in (oiio.FLOAT, oiio.HALF, oiio.DOUBLE)
        bits = spec.get_int_attribute("oiio:BitsPerSample", 8 * spec.format.size())
        if integer and bits != 8:
            notes.append(f"{bits}-bit values scaled to [0, 1]")
        alpha = spec.alpha_channel
        names = tuple(spec.channelnames)
    finally:
        inp.close()
    pixels = np.asarray(pixels, dtype=np.float32)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    kept = pixels.shape[2]
    pixels = _select_channels(path, pixels, alpha, names)
    if pixels.shape[2] < kept:
        notes.append(f"{kept - pixels.shape[2]} extra channel(s) ignored")
    alpha = pixels.shape[2] - 1 if pixels.shape[2] in (2, 4) else -1
    if orientation != 1:
        pixels = _reorient(path, pixels, orientation)
        notes.append(f"turned upright (orientation tag {orientation})")
    return pixels, alpha, unassociated, integer


def _select_channels(path: Path, pixels: np.ndarray, alpha: int, names: tuple) -> np.ndarray:
    """Reduce to grey, grey+alpha, RGB or RGBA, alpha last."""
    nchannels = pixels.shape[2]
    colour = [c for c in range(nchannels) if c != alpha]
    if len(colour) >= 3:
        by_name = {n.upper(): i for i, n in enumerate(names)}
        if all(n in by_name for n in "RGB"):
            colour = [by_name["R"], by_name["G"], by_name["B"]]
        else:
            colour = colour[:3]
    elif len(colour) != 1:
        raise FileError(str(path), f"unsupported channel layout {', '.join(names)} "
                                   "(expected grey, grey+alpha, RGB or RGBA)")
    keep = colour + ([alpha] if alpha >= 0 else [])
    return pixels[:, :, keep] if keep != list(range(nchannels)) else pixels


def _reorient(path: Path, pixels: np.ndarray, orientation: int) -> np.ndarray:
    """Apply an EXIF/TIFF Orientation tag, so the array is the image as a
    viewer displays it."""
    buf = oiio.ImageBuf(np.ascontiguousarray(pixels))
    buf.specmod().attribute("Orientation", int(orientation))
    turned = oiio.ImageBufAlgo.reorient(buf)
    if turned.has_error:
        raise FileError(str(path), f"cannot apply the image's orientation: {_oiio_message(turned.geterror())}")
    return np.asarray(turned.get_pixels(oiio.FLOAT), dtype=np.float32).reshape(
        turned.spec().height, turned.spec().width, pixels.shape[2])


def _resize(path: Path, rgb: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    width, height = size
    src_h, src_w = rgb.shape[:2]
    shrinking = width <= src_w and height <= src_h
    buf = oiio.ImageBuf(np.ascontiguousarray(rgb))
    roi = oiio.ROI(0, width, 0, height, 0, 1, 0, rgb.shape[2])
    out = oiio.ImageBufAlgo.resize(buf, filtername=SHRINK_FILTER if shrinking else ENLARGE_FILTER, roi=roi)
    if out.has_error:
        raise FileError(str(path), f"cannot resize to {width}x{height}: {_oiio_message(out.geterror())}")
    return np.asarray(out.get_pixels(oiio.FLOAT), dtype=np.float32).reshape(height, width, rgb.shape[2])


def _check_size_argument(size) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise ValueError(f"size must be (width, height), got {size!r}") from None
    if width <= 0 or height <= 0:
        raise ValueError(f"size must be positive, got {width}x{height}")
    return width, height


def same_aspect(a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether sizes ``a`` and ``b`` (width, height) have the same aspect
    ratio to within half a pixel (512x256 and 64x32 do; 255x128 and 64x32
    too)."""
    (aw, ah), (bw, bh) = a, b
    return round(bw * ah / aw) == bh or round(bh * aw / ah) == bw


def read_image(path: PathLike, size: tuple[int, int] | None = None,
               max_pixels: int = DEFAULT_MAX_PIXELS, *, resample: bool = False,
               report=None) -> np.ndarray:
    """Read an image as an ``H x W x 3`` float32 array, top row first.

    Formats: whatever OpenImageIO reads (PNG, JPEG, TIFF, EXR, HDR, ...),
    and ``.npy`` float arrays of shape HxW or HxWx3.  Integer files are
    scaled to [0, 1] (8-bit v -> v/255, 16-bit v -> v/65535), with no colour
    space conversion; float files are taken as they are.  Greyscale becomes
    R = G = B.  Alpha is composited over white: ``rgb*a + (1 - a)`` for
    files that store colour unassociated (PNG), ``rgb + (1 - a)`` for files
    that store it premultiplied (EXR).  An EXIF/TIFF orientation tag is
    applied.

    ``size=(W, H)`` resizes after compositing with OpenImageIO's
    ``ImageBufAlgo.resize``, which maps the full image onto the new size:
    a lanczos3 filter when shrinking in both directions, blackman-harris
    otherwise.  Lanczos overshoots slightly at edges, so results from
    integer files are clipped back to [0, 1].  A size of another aspect
    ratio than the image's (``same_aspect``) is a ``FileError`` unless
    ``resample`` is true, which stretches the image.

    ``report``, when given, is called once with one line,
    ``"PATH: note: ..."``, listing every conversion that changed what the
    file holds: resampling, alpha composited (where some pixel is not
    opaque), grey expanded, a bit depth other than 8, extra channels
    dropped, an orientation applied.

    Raises ``FileError`` for a missing, empty, unreadable, truncated or
    corrupt file, a file that is not an image, an image with no pixels, one
    with more than ``max_pixels`` pixels (checked before its pixels are
    read), and a float image containing NaN or infinite values.
    """
    path = Path(path)
    if size is not None:
        size = _check_size_argument(size)
    _check_readable_file(path)
    notes: list[str] = []
    if path.suffix.lower() == ".npy":
        pixels = _read_npy(path, max_pixels)
        alpha, unassociated, integer = -1, False, False
    else:
        pixels, alpha, unassociated, integer = _read_oiio(path, max_pixels, notes)

    bad = ~np.isfinite(pixels).all(axis=2)
    if bad.any():
        raise FileError(str(path), f"{int(bad.sum())} of {bad.size} pixels have NaN or infinite values")

    source = (pixels.shape[1], pixels.shape[0])
    if size is not None and not resample and not same_aspect(source, size):
        keep = (size[0], max(1, round(size[0] * source[1] / source[0])))
        raise FileError(str(path), f"the image is {source[0]}x{source[1]}, and the size {size[0]}x{size[1]} "
                                   f"has another aspect ratio; give a size of the same shape (such as "
                                   f"{keep[0]}x{keep[1]}), or --resample (resample=True) to stretch it")

    if alpha >= 0:
        a = pixels[:, :, alpha:alpha + 1]
        colour = pixels[:, :, :alpha]
        colour = colour * a + (1.0 - a) if unassociated else colour + (1.0 - a)
        translucent = int(np.count_nonzero(a < 1.0))
        if translucent:
            notes.append(f"alpha composited over white ({translucent} of {a.size} pixels not opaque)")
    else:
        colour = pixels
    if colour.shape[2] == 1:
        colour = np.repeat(colour, 3, axis=2)
        notes.append("grey expanded to RGB")

    if size is not None and size != source:
        colour = _resize(path, colour, size)
        if integer:
            colour = np.clip(colour, 0.0, 1.0)
        how = "downsampled" if size[0] <= source[0] and size[1] <= source[1] else "upsampled"
        if not same_aspect(source, size):
            how = "stretched (--resample)"
        notes.append(f"{how} from {source[0]}x{source[1]} to {size[0]}x{size[1]}")
    if notes and report is not None:
        report(f"{path}: note: the image was converted: {', '.join(notes)}")
    return np.ascontiguousarray(colour, dtype=np.float32)


def _as_rgb(rgb) -> np.ndarray:
    arr = np.asarray(rgb)
    if arr.ndim == 2:
        arr = arr[:, :, None].repeat(3, axis=2)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"an image must be HxWx3 (or HxW), got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"an image must have pixels, got shape {arr.shape}")
    return np.ascontiguousarray(arr, dtype=np.float32)


def _quantise(rgb: np.ndarray, levels: int, dtype) -> np.ndarray:
    """Clip to [0, 1] and round to the nearest of ``levels`` steps; NaN
    becomes 0."""
    clean = np.nan_to_num(rgb, nan=0.0, posinf=1.0, neginf=0.0)
    return np.rint(np.clip(clean, 0.0, 1.0) * levels).astype(dtype)


def _write_oiio(target: PathLike, temp: Path, pixels: np.ndarray, basetype, attributes: dict) -> None:
    height, width, nchannels = pixels.shape
    spec = oiio.ImageSpec(width, height, nchannels, basetype)
    for name, value in attributes.items():
        spec.attribute(name, value)
    oiio.geterror()
    out = oiio.ImageOutput.create(str(temp))
    if out is None:
        raise FileError(str(target), f"cannot write: {_oiio_message(oiio.geterror())}")
    try:
        if not out.open(str(temp), spec):
            raise FileError(str(target), f"cannot write: {_oiio_message(out.geterror())}")
        if not out.write_image(pixels):
            raise FileError(str(target), f"cannot write: {_oiio_message(out.geterror())}")
    finally:
        out.close()


def write_image(path: PathLike, rgb) -> None:
    """Write an ``H x W x 3`` (or ``H x W``) image, top row first, in the
    format its extension names; atomically.

    ``.png`` and ``.jpg``/``.jpeg`` store 8 bits and ``.tif``/``.tiff`` 16
    bits per channel: values are clipped to [0, 1] and rounded to the
    nearest level, NaN written as 0.  ``.exr`` stores float32 values as they
    are; ``.npy`` is ``np.save`` of the float32 array.  Any other extension
    raises ``FileError`` listing the supported ones.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in WRITE_FORMATS:
        supported = ", ".join(WRITE_FORMATS)
        raise FileError(str(path), f"cannot write images with extension '{path.suffix}' "
                                   f"(supported: {supported})")
    pixels = _as_rgb(rgb)
    with atomic_path(path) as temp:
        if suffix == ".npy":
            with open(temp, "wb") as f:
                np.save(f, pixels, allow_pickle=False)
        elif suffix == ".png":
            _write_oiio(path, temp, _quantise(pixels, 255, np.uint8), oiio.UINT8, {})
        elif suffix in (".jpg", ".jpeg"):
            _write_oiio(path, temp, _quantise(pixels, 255, np.uint8), oiio.UINT8,
                        {"Compression": f"jpeg:{JPEG_QUALITY}"})
        elif suffix in (".tif", ".tiff"):
            _write_oiio(path, temp, _quantise(pixels, 65535, np.uint16), oiio.UINT16, {})
        else:  # .exr
            _write_oiio(path, temp, pixels, oiio.FLOAT, {})


def gradient_scale(grad) -> float:
    """The robust maximum used to colour a gradient map: the 99th
    percentile of |g| over the finite, non-zero pixels (edge gradients are
    non-zero on a small fraction of the pixels only, so zeros are left out),
    or 1.0 when there are none."""
    g = np.abs(np.asarray(grad, dtype=np.float64))
    g = g[np.isfinite(g) & (g > 0)]
    if g.size == 0:
        return 1.0
    scale = float(np.percentile(g, 99))
    return scale if scale > 0 else 1.0


def gradient_rgb(grad, scale: float | None = None) -> np.ndarray:
    """Colour an ``H x W`` gradient map: white at zero, towards pure red
    (1, 0, 0) for positive values and pure blue (0, 0, 1) for negative
    ones, linear in ``g / scale`` and saturated beyond ``scale`` (default:
    ``gradient_scale(grad)``).  Non-finite pixels are black."""
    g = np.asarray(grad, dtype=np.float64)
    if g.ndim != 2:
        raise ValueError(f"a gradient map must be HxW, got shape {g.shape}")
    if scale is None:
        scale = gradient_scale(g)
    finite = np.isfinite(g)
    t = np.clip(np.where(finite, g, 0.0) / scale, -1.0, 1.0)
    pos = np.maximum(t, 0.0)
    neg = np.maximum(-t, 0.0)
    rgb = np.stack([1.0 - neg, 1.0 - pos - neg, 1.0 - pos], axis=2)
    rgb[~finite] = 0.0
    return rgb.astype(np.float32)


def write_gradient_png(path: PathLike, grad, scale: float | None = None) -> float:
    """Write a gradient map as an image (PNG, or any format ``write_image``
    knows from the extension), coloured by ``gradient_rgb``: red for
    positive, blue for negative, white at zero, full colour at the robust
    maximum ``gradient_scale(grad)`` (the 99th percentile of |g| over the
    non-zero pixels) unless ``scale`` is given.  Returns the scale used."""
    g = np.asarray(grad, dtype=np.float64)
    if scale is None:
        scale = gradient_scale(g)
    write_image(path, gradient_rgb(g, scale))
    return scale
