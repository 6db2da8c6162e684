"""Tests for adelta.io: images, parameter files and atomic output.

OpenImageIO is imported unconditionally: without it these tests must fail,
not skip.  Every bad file is made in tmp_path.
"""

from __future__ import annotations

import json
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest
from hypothesis import given, settings, strategies as st

from adelta.diagnostics import FileError
from adelta.io import atomic, images
from adelta.io.atomic import atomic_path, atomic_write_bytes, atomic_write_text, check_output_path
from adelta.io.images import gradient_rgb, gradient_scale, read_image, write_gradient_png, write_image
from adelta.io.paramfile import dump_params, load_params, save_params
from adelta.params import ParamInfo, ParamLayout


# --- helpers ----------------------------------------------------------------

def write_raw(path: Path, pixels: np.ndarray, basetype, attributes: dict | None = None) -> Path:
    """Write pixels with OpenImageIO as stored: no quantising by adelta, and
    alpha taken as unassociated so that PNG keeps the exact values."""
    pixels = np.ascontiguousarray(pixels)
    if pixels.ndim == 2:
        pixels = pixels[:, :, None]
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], basetype)
    spec.attribute("oiio:UnassociatedAlpha", 1)
    for name, value in (attributes or {}).items():
        spec.attribute(name, value)
    out = oiio.ImageOutput.create(str(path))
    assert out is not None, oiio.geterror()
    assert out.open(str(path), spec), out.geterror()
    assert out.write_image(pixels), out.geterror()
    out.close()
    return path


def write_image_file(path: Path, rgb: np.ndarray) -> Path:
    write_image(path, rgb)
    return path


def png_chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)


def png_header_only(path: Path, width: int, height: int) -> Path:
    """A PNG whose header claims width x height RGB pixels, with no pixel data."""
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + png_chunk(b"IHDR", ihdr)
                     + png_chunk(b"IDAT", zlib.compress(b"")) + png_chunk(b"IEND", b""))
    return path


def noise(h: int, w: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).random((h, w, 3)).astype(np.float32)


def smooth(h: int, w: int) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    return np.stack([(x + 0.5) / w, (y + 0.5) / h, 0.5 * np.ones_like(x)], axis=2).astype(np.float32)


def leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if ".tmp" in p.name)


def expect_file_error(path: Path, *fragments: str, **kwargs) -> FileError:
    with pytest.raises(FileError) as info:
        read_image(path, **kwargs)
    err = info.value
    assert str(path) in str(err)
    for fragment in fragments:
        assert fragment in err.message, err.message
    return err


# --- reading: errors --------------------------------------------------------

def test_missing_file(tmp_path):
    expect_file_error(tmp_path / "nope.png", "no such file")


def test_empty_file(tmp_path):
    path = tmp_path / "empty.png"
    path.write_bytes(b"")
    expect_file_error(path, "empty")


def test_directory(tmp_path):
    expect_file_error(tmp_path, "directory")


def test_text_named_png(tmp_path):
    path = tmp_path / "text.png"
    path.write_text("this is not an image\n")
    expect_file_error(path, "cannot read as an image")


def test_text_with_unknown_extension(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("hello\n")
    expect_file_error(path, "cannot read as an image")


def test_truncated_png_pixel_data(tmp_path):
    whole = write_image_file(tmp_path / "whole.png", noise(128, 128))
    path = tmp_path / "truncated.png"
    path.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    expect_file_error(path, "truncated or corrupt")


def test_truncated_png_header(tmp_path):
    whole = write_image_file(tmp_path / "whole.png", noise(4, 4))
    path = tmp_path / "cut.png"
    path.write_bytes(whole.read_bytes()[:20])
    expect_file_error(path)


def test_truncated_jpeg(tmp_path):
    # libjpeg returns pixels for a truncated file, with only a warning.
    whole = write_image_file(tmp_path / "whole.jpg", noise(128, 128))
    path = tmp_path / "truncated.jpg"
    path.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    expect_file_error(path, "truncated or corrupt")


def test_truncated_exr(tmp_path):
    whole = write_image_file(tmp_path / "whole.exr", noise(128, 128))
    path = tmp_path / "truncated.exr"
    path.write_bytes(whole.read_bytes()[: whole.stat().st_size // 2])
    expect_file_error(path, "truncated or corrupt")


def test_garbage_after_png_signature(tmp_path):
    path = tmp_path / "garbage.png"
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 4)
    expect_file_error(path)


def test_zero_size_png(tmp_path):
    expect_file_error(png_header_only(tmp_path / "zero.png", 0, 0))


def test_zero_size_npy(tmp_path):
    path = tmp_path / "zero.npy"
    np.save(path, np.zeros((0, 5, 3), np.float32))
    expect_file_error(path, "no pixels", "5x0")


def test_over_pixel_budget(tmp_path):
    path = write_image_file(tmp_path / "big.png", noise(20, 30))
    expect_file_error(path, "30x20", "600", "500", max_pixels=500)
    assert read_image(path, max_pixels=600).shape == (20, 30, 3)


def test_pixel_budget_checked_before_reading(tmp_path):
    # The header claims 10000x8000 pixels and there are none: the budget
    # check must come first, from the header alone.
    path = png_header_only(tmp_path / "claims.png", 10000, 8000)
    err = expect_file_error(path, "10000x8000", "64,000,000")
    assert "truncated" not in err.message


def test_exr_with_nan_and_inf(tmp_path):
    pixels = np.full((2, 3, 3), 0.5, np.float32)
    pixels[0, 0, 1] = np.nan
    pixels[1, 2, 0] = np.inf
    pixels[1, 1, 2] = -np.inf
    path = write_raw(tmp_path / "nan.exr", pixels, oiio.FLOAT)
    expect_file_error(path, "3 of 6 pixels", "NaN or infinite")


def test_npy_with_nan(tmp_path):
    path = tmp_path / "nan.npy"
    pixels = np.zeros((2, 2, 3), np.float32)
    pixels[1, 1, 1] = np.nan
    np.save(path, pixels)
    expect_file_error(path, "1 of 4 pixels")


def test_npy_wrong_shape_and_dtype(tmp_path):
    path = tmp_path / "shape.npy"
    np.save(path, np.zeros((2, 2, 5), np.float32))
    expect_file_error(path, "shape")
    np.save(path, np.zeros((2, 2, 3), np.int32))
    expect_file_error(path, "floating")
    path.write_bytes(b"not numpy at all")
    expect_file_error(path, ".npy")


def test_errors_are_file_errors_only(tmp_path):
    # Whatever is wrong, the caller sees FileError and nothing else.
    cases = {"a.png": b"", "b.png": b"\x89PNG", "c.jpg": b"\xff\xd8\xff", "d.exr": b"v/1\x01junk",
             "e.tif": b"II*\x00junk", "f.hdr": b"#?RADIANCE\njunk"}
    for name, data in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(FileError):
            read_image(path)


# --- reading: values --------------------------------------------------------

def test_one_pixel(tmp_path):
    path = write_raw(tmp_path / "one.png", np.array([[[10, 20, 30]]], np.uint8), oiio.UINT8)
    got = read_image(path)
    assert got.shape == (1, 1, 3) and got.dtype == np.float32
    np.testing.assert_allclose(got[0, 0], np.array([10, 20, 30]) / 255, atol=1e-7)


def test_eight_bit_all_levels(tmp_path):
    levels = np.arange(256, dtype=np.uint8).reshape(16, 16)
    path = write_raw(tmp_path / "levels.png", np.stack([levels] * 3, axis=2), oiio.UINT8)
    got = read_image(path)
    np.testing.assert_array_equal(np.rint(got[:, :, 0] * 255).astype(int), levels)
    np.testing.assert_allclose(got[:, :, 0], levels / 255.0, atol=1e-7)


def test_greyscale_expanded(tmp_path):
    grey = np.array([[0, 64], [128, 255]], np.uint8)
    got = read_image(write_raw(tmp_path / "grey.png", grey, oiio.UINT8))
    assert got.shape == (2, 2, 3)
    for c in range(3):
        np.testing.assert_allclose(got[:, :, c], grey / 255.0, atol=1e-7)


def test_sixteen_bit_exact(tmp_path):
    values = np.array([[0, 1, 2, 255, 256, 12345, 32768, 65534, 65535]], np.uint16)
    got = read_image(write_raw(tmp_path / "deep.png", values, oiio.UINT16))
    np.testing.assert_array_equal(np.rint(got[:, :, 1].astype(np.float64) * 65535), values)
    np.testing.assert_allclose(got[:, :, 0], values / 65535.0, rtol=1e-7, atol=1e-9)


def test_rgba_composited_over_white(tmp_path):
    rgba = np.array([[[255, 0, 0, 128], [0, 0, 255, 0], [10, 200, 30, 255], [0, 0, 0, 64]]], np.uint8)
    got = read_image(write_raw(tmp_path / "rgba.png", rgba, oiio.UINT8))
    rgb, a = rgba[..., :3] / 255.0, rgba[..., 3:] / 255.0
    np.testing.assert_allclose(got, rgb * a + (1 - a), atol=1e-6)
    np.testing.assert_allclose(got[0, 1], [1, 1, 1], atol=1e-7)  # transparent is white


def test_grey_alpha_composited_over_white(tmp_path):
    ga = np.array([[[100, 128], [0, 255], [0, 0]]], np.uint8)
    got = read_image(write_raw(tmp_path / "ga.png", ga, oiio.UINT8))
    a = ga[..., 1] / 255.0
    expected = ga[..., 0] / 255.0 * a + (1 - a)
    for c in range(3):
        np.testing.assert_allclose(got[..., c], expected, atol=1e-6)


def test_sixteen_bit_rgba(tmp_path):
    rgba = np.array([[[65535, 0, 30000, 40000]]], np.uint16)
    got = read_image(write_raw(tmp_path / "rgba16.png", rgba, oiio.UINT16))
    a = 40000 / 65535
    np.testing.assert_allclose(got[0, 0], np.array([65535, 0, 30000]) / 65535 * a + (1 - a), atol=1e-6)


def test_exr_alpha_is_premultiplied(tmp_path):
    # EXR stores colour premultiplied by alpha: over white is rgb + (1 - a).
    rgba = np.array([[[0.25, 0.0, 0.5, 0.5]]], np.float32)
    got = read_image(write_raw(tmp_path / "alpha.exr", rgba, oiio.FLOAT))
    np.testing.assert_allclose(got[0, 0], [0.75, 0.5, 1.0], atol=1e-7)


def test_top_row_first(tmp_path):
    pixels = np.zeros((3, 2, 3), np.float32)
    pixels[0] = 1.0  # top row white
    for suffix in (".png", ".exr", ".tif", ".npy"):
        got = read_image(write_image_file(tmp_path / f"rows{suffix}", pixels))
        np.testing.assert_allclose(got[0], 1.0, err_msg=suffix)
        np.testing.assert_allclose(got[1:], 0.0, err_msg=suffix)


def test_orientation_tag_applied(tmp_path):
    stored = np.arange(6, dtype=np.uint8).reshape(2, 3) * 40
    path = write_raw(tmp_path / "turned.tif", stored, oiio.UINT8, {"Orientation": 6})
    got = read_image(path)
    assert got.shape == (3, 2, 3)  # orientation 6: rotate 90 degrees clockwise to display
    np.testing.assert_allclose(got[..., 0] * 255, np.rot90(stored, k=-1), atol=1e-4)


def test_hdr_read(tmp_path):
    pixels = smooth(8, 8) * 4.0
    got = read_image(write_raw(tmp_path / "light.hdr", pixels, oiio.FLOAT))
    np.testing.assert_allclose(got, pixels, rtol=0.02)


def test_extra_exr_channels_ignored(tmp_path):
    pixels = np.zeros((1, 1, 5), np.float32)
    pixels[0, 0] = [0.1, 0.2, 0.3, 1.0, 7.0]
    spec = oiio.ImageSpec(1, 1, 5, oiio.FLOAT)
    spec.channelnames = ("R", "G", "B", "A", "Z")
    spec.alpha_channel = 3
    out = oiio.ImageOutput.create(str(tmp_path / "aov.exr"))
    assert out.open(str(tmp_path / "aov.exr"), spec)
    out.write_image(pixels)
    out.close()
    np.testing.assert_allclose(read_image(tmp_path / "aov.exr")[0, 0], [0.1, 0.2, 0.3], atol=1e-7)


# --- round trips ------------------------------------------------------------

def test_round_trip_png(tmp_path):
    pixels = noise(17, 23)
    got = read_image(write_image_file(tmp_path / "n.png", pixels))
    assert got.shape == pixels.shape
    assert np.abs(got - pixels).max() <= 0.5 / 255 + 1e-6
    # Exactly the nearest 8-bit level.
    np.testing.assert_array_equal(np.rint(got * 255), np.rint(pixels * 255))


def test_round_trip_exr_exact(tmp_path):
    pixels = noise(17, 23) * 3.0 - 1.0  # outside [0, 1] too
    pixels[0, 0] = [1e-8, 65504.0, 123456.78]
    got = read_image(write_image_file(tmp_path / "n.exr", pixels))
    np.testing.assert_array_equal(got, pixels)


def test_round_trip_tiff(tmp_path):
    pixels = noise(9, 11)
    for suffix in (".tif", ".tiff"):
        got = read_image(write_image_file(tmp_path / f"n{suffix}", pixels))
        assert np.abs(got - pixels).max() <= 0.5 / 65535 + 1e-7


def test_round_trip_jpeg(tmp_path):
    pixels = smooth(32, 48)
    for suffix in (".jpg", ".jpeg"):
        got = read_image(write_image_file(tmp_path / f"s{suffix}", pixels))
        assert got.shape == pixels.shape
        assert np.abs(got - pixels).mean() < 0.01


def test_round_trip_npy_exact(tmp_path):
    pixels = noise(5, 7) * 10 - 5
    path = write_image_file(tmp_path / "n.npy", pixels)
    raw = np.load(path)
    assert raw.dtype == np.float32 and raw.shape == (5, 7, 3)
    np.testing.assert_array_equal(read_image(path), pixels)


def test_png_clips_and_rounds(tmp_path):
    pixels = np.array([[[-0.5, 1.5, np.nan], [0.5 / 255 - 1e-4, 0.5 / 255 + 1e-4, 1.0]]], np.float32)
    got = read_image(write_image_file(tmp_path / "clip.png", pixels))
    np.testing.assert_array_equal(np.rint(got * 255), [[[0, 255, 0], [0, 1, 255]]])


def test_write_greyscale_array(tmp_path):
    grey = np.linspace(0, 1, 12, dtype=np.float32).reshape(3, 4)
    got = read_image(write_image_file(tmp_path / "g.exr", grey))
    for c in range(3):
        np.testing.assert_array_equal(got[..., c], grey)


def test_write_unknown_extension(tmp_path):
    with pytest.raises(FileError) as info:
        write_image(tmp_path / "out.bmp", noise(2, 2))
    for ext in (".png", ".exr", ".tif", ".jpg", ".npy"):
        assert ext in info.value.message
    with pytest.raises(FileError):
        write_image(tmp_path / "noextension", noise(2, 2))
    assert list(tmp_path.iterdir()) == []


def test_write_bad_shape(tmp_path):
    with pytest.raises(ValueError):
        write_image(tmp_path / "x.png", np.zeros((2, 2, 4)))
    with pytest.raises(ValueError):
        write_image(tmp_path / "x.png", np.zeros((0, 2, 3)))


def test_write_into_missing_directory(tmp_path):
    with pytest.raises(FileError) as info:
        write_image(tmp_path / "no" / "such" / "x.png", noise(2, 2))
    assert "does not exist" in info.value.message


def test_write_uppercase_extension(tmp_path):
    pixels = noise(3, 3)
    got = read_image(write_image_file(tmp_path / "UP.PNG", pixels))
    assert np.abs(got - pixels).max() <= 0.5 / 255 + 1e-6


# --- resizing ---------------------------------------------------------------

def test_resize_shape(tmp_path):
    path = write_image_file(tmp_path / "n.png", noise(40, 60))
    assert read_image(path, size=(30, 20)).shape == (20, 30, 3)
    assert read_image(path, size=(120, 80)).shape == (80, 120, 3)
    assert read_image(path, size=(90, 10), resample=True).shape == (10, 90, 3)
    assert read_image(path, size=(60, 40)).shape == (40, 60, 3)


# --- conversions of a target: an aspect change refused, the rest reported ---

def test_target_aspect_ratio_change_is_an_error_unless_resampled(tmp_path):
    path = write_image_file(tmp_path / "wide.png", noise(256, 512))
    err = expect_file_error(path, "512x256", "64x64", "aspect ratio", "--resample", size=(64, 64))
    assert "64x32" in str(err)  # the size of the same shape is suggested
    assert read_image(path, size=(64, 64), resample=True).shape == (64, 64, 3)
    assert read_image(path, size=(64, 32)).shape == (32, 64, 3)
    odd = write_image_file(tmp_path / "odd.png", noise(128, 255))  # within half a pixel of 2:1
    assert read_image(odd, size=(64, 32)).shape == (32, 64, 3)


def _grey_png(path: Path) -> Path:
    return write_raw(path, (noise(16, 16)[:, :, :1] * 255).astype(np.uint8), oiio.UINT8)


def _alpha_png(path: Path) -> Path:
    pixels = np.full((16, 16, 4), 255, np.uint8)
    pixels[:4, :4, 3] = 128
    return write_raw(path, pixels, oiio.UINT8)


def _sixteen_bit_tif(path: Path) -> Path:
    return write_raw(path, (noise(16, 16) * 65535).astype(np.uint16), oiio.UINT16)


@pytest.mark.parametrize("make,size,fragment", [
    (lambda p: write_image_file(p / "t.png", noise(16, 16)), (32, 32), "upsampled from 16x16 to 32x32"),
    (lambda p: write_image_file(p / "t.png", noise(16, 16)), (8, 8), "downsampled from 16x16 to 8x8"),
    (lambda p: write_image_file(p / "t.png", noise(16, 32)), (16, 16), "stretched (--resample) from 32x16"),
    (lambda p: _grey_png(p / "g.png"), None, "grey expanded to RGB"),
    (lambda p: _alpha_png(p / "a.png"), None, "alpha composited over white (16 of 256 pixels"),
    (lambda p: _sixteen_bit_tif(p / "t.tif"), None, "16-bit"),
], ids=["upsampled", "downsampled", "stretched", "grey", "alpha", "16bit"])
def test_every_target_conversion_is_reported_on_one_line(tmp_path, make, size, fragment):
    path = make(tmp_path)
    lines = []
    read_image(path, size=size, resample=True, report=lines.append)
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"{path}: note: ") and fragment in lines[0], lines


def test_several_conversions_share_the_one_line(tmp_path):
    lines = []
    read_image(_grey_png(tmp_path / "g.png"), size=(32, 32), report=lines.append)
    assert len(lines) == 1 and "grey expanded" in lines[0] and "upsampled" in lines[0], lines


def test_unconverted_target_is_not_reported(tmp_path):
    lines = []
    for path in (write_image_file(tmp_path / "t.png", noise(16, 16)),
                 write_image_file(tmp_path / "t.exr", noise(16, 16))):
        read_image(path, size=(16, 16), report=lines.append)
    opaque = np.full((16, 16, 4), 255, np.uint8)  # an alpha channel that changes nothing
    read_image(write_raw(tmp_path / "o.png", opaque, oiio.UINT8), report=lines.append)
    assert lines == []


def test_resize_same_size_is_identity(tmp_path):
    path = write_image_file(tmp_path / "n.exr", noise(8, 8))
    np.testing.assert_array_equal(read_image(path, size=(8, 8)), read_image(path))


def test_resize_smooth_image_values(tmp_path):
    # A linear ramp stays the same ramp at the new pixel centres.
    path = write_image_file(tmp_path / "ramp.exr", smooth(64, 96))
    for w, h in ((48, 32), (24, 16), (192, 128)):
        got = read_image(path, size=(w, h))
        expected = smooth(h, w)
        inner = (slice(4, -4), slice(4, -4))  # away from the border, where filters see padding
        np.testing.assert_allclose(got[inner], expected[inner], atol=2e-3)


def test_resize_stays_in_unit_range_for_8bit(tmp_path):
    pixels = np.zeros((32, 32, 3), np.float32)
    pixels[:, 16:] = 1.0  # a hard edge: lanczos rings
    got = read_image(write_image_file(tmp_path / "edge.png", pixels), size=(11, 11))
    assert got.min() >= 0.0 and got.max() <= 1.0


def test_resize_bad_size(tmp_path):
    path = write_image_file(tmp_path / "n.png", noise(4, 4))
    for bad in ((0, 4), (4, -1), "4x4", (4,)):
        with pytest.raises(ValueError):
            read_image(path, size=bad)


# --- gradient maps ----------------------------------------------------------

def test_gradient_colours(tmp_path):
    grad = np.array([[1.0, -1.0, 0.0, 0.5, np.nan]])
    rgb = gradient_rgb(grad, scale=1.0)
    np.testing.assert_allclose(rgb[0, 0], [1, 0, 0])
    np.testing.assert_allclose(rgb[0, 1], [0, 0, 1])
    np.testing.assert_allclose(rgb[0, 2], [1, 1, 1])
    np.testing.assert_allclose(rgb[0, 3], [1, 0.5, 0.5])
    np.testing.assert_allclose(rgb[0, 4], [0, 0, 0])


def test_gradient_scale_is_robust():
    grad = np.zeros((100, 100))
    grad[:5, :] = np.linspace(0.01, 1.0, 500).reshape(5, 100)
    grad[9, 0] = 1e6  # one outlier does not wash the map out
    scale = gradient_scale(grad)
    assert scale == pytest.approx(np.percentile(np.abs(grad[grad != 0]), 99))
    assert 0.9 < scale < 1.0
    assert gradient_scale(np.zeros((3, 3))) == 1.0


def test_gradient_sparse_edges_visible(tmp_path):
    # An edge gradient is non-zero on far fewer than 1% of pixels.
    grad = np.zeros((100, 100))
    grad[50, 10:20] = 3.0
    grad[60, 10:15] = -3.0
    path = tmp_path / "grad.png"
    assert write_gradient_png(path, grad) == pytest.approx(3.0)
    got = read_image(path)
    np.testing.assert_allclose(got[50, 10], [1, 0, 0])
    np.testing.assert_allclose(got[60, 10], [0, 0, 1])
    np.testing.assert_allclose(got[0, 0], [1, 1, 1])


# --- atomic output ----------------------------------------------------------

def test_atomic_write_bytes_and_text(tmp_path):
    path = tmp_path / "a.txt"
    atomic_write_bytes(path, b"one")
    assert path.read_bytes() == b"one"
    atomic_write_text(path, "two\nlines\n")
    assert path.read_bytes() == b"two\nlines\n"
    assert leftovers(tmp_path) == []


def test_atomic_respects_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "m.txt", "x")
    finally:
        os.umask(old)
    assert (tmp_path / "m.txt").stat().st_mode & 0o777 == 0o644


def test_atomic_path_same_directory_and_suffix(tmp_path):
    target = tmp_path / "render.png"
    with atomic_path(target) as temp:
        assert temp.parent == tmp_path
        assert temp.suffix == ".png"
        assert temp != target
        assert not target.exists()
        temp.write_bytes(b"data")
    assert target.read_bytes() == b"data"
    assert leftovers(tmp_path) == []


def test_atomic_failure_keeps_original(tmp_path):
    target = tmp_path / "keep.json"
    target.write_text("original")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as temp:
            temp.write_text("half writ")
            raise RuntimeError("boom")
    assert target.read_text() == "original"
    assert leftovers(tmp_path) == []


def test_atomic_interrupt_keeps_original(tmp_path):
    target = tmp_path / "keep.csv"
    target.write_text("original")
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as temp:
            temp.write_text("partial")
            raise KeyboardInterrupt
    assert target.read_text() == "original"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.csv"]


def test_atomic_failure_without_original_leaves_nothing(tmp_path):
    with pytest.raises(ValueError):
        with atomic_path(tmp_path / "new.txt") as temp:
            temp.write_text("x")
            raise ValueError
    assert list(tmp_path.iterdir()) == []


def test_atomic_writer_that_removes_its_file(tmp_path):
    with pytest.raises(FileError):
        with atomic_path(tmp_path / "gone.txt") as temp:
            temp.unlink()
    assert list(tmp_path.iterdir()) == []


def test_write_image_failure_keeps_original(tmp_path, monkeypatch):
    target = tmp_path / "render.png"
    write_image(target, noise(4, 4))
    before = target.read_bytes()

    def failing_writer(path, temp, *args):
        temp.write_bytes(b"partial png")
        raise FileError(str(path), "cannot write: disk full")

    monkeypatch.setattr(images, "_write_oiio", failing_writer)
    with pytest.raises(FileError):
        write_image(target, noise(4, 4, seed=1))
    assert target.read_bytes() == before
    assert leftovers(tmp_path) == []


def test_atomic_into_missing_directory(tmp_path):
    with pytest.raises(FileError) as info:
        atomic_write_text(tmp_path / "missing" / "x.txt", "x")
    assert "does not exist" in info.value.message


def test_atomic_over_directory(tmp_path):
    (tmp_path / "d").mkdir()
    with pytest.raises(FileError):
        atomic_write_text(tmp_path / "d", "x")


# --- check_output_path ------------------------------------------------------

def test_check_output_ok(tmp_path):
    src = tmp_path / "shader.adsl"
    src.write_text("x")
    assert check_output_path(tmp_path / "out.png", [src]) == (tmp_path / "out.png").resolve()
    assert check_output_path(tmp_path / "out.png", []) == (tmp_path / "out.png").resolve()


def test_check_output_refuses_input(tmp_path, monkeypatch):
    src = tmp_path / "target.png"
    src.write_bytes(b"x")
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.png").symlink_to(src)
    os.link(src, tmp_path / "hard.png")
    monkeypatch.chdir(tmp_path)
    for out in (src, tmp_path / "sub" / ".." / "target.png", "target.png", tmp_path / "link.png",
                tmp_path / "hard.png"):
        with pytest.raises(FileError) as info:
            check_output_path(out, [tmp_path / "other.adsl", src])
        assert "refusing to overwrite the input file" in info.value.message
    assert src.read_bytes() == b"x"


def test_check_output_missing_directory(tmp_path):
    with pytest.raises(FileError) as info:
        check_output_path(tmp_path / "nope" / "out.png", [])
    assert "does not exist" in info.value.message


def test_check_output_unwritable_directory(tmp_path, monkeypatch):
    # Running as root, chmod would not stop us: ask os.access instead.
    real_access = os.access
    monkeypatch.setattr(atomic.os, "access",
                        lambda p, mode: False if Path(p) == tmp_path else real_access(p, mode))
    with pytest.raises(FileError) as info:
        check_output_path(tmp_path / "out.png", [])
    assert "not writable" in info.value.message


def test_check_output_is_directory(tmp_path):
    with pytest.raises(FileError) as info:
        check_output_path(tmp_path, [])
    assert "directory" in info.value.message


# --- parameter files --------------------------------------------------------

@pytest.fixture
def layout() -> ParamLayout:
    return ParamLayout([
        ParamInfo("center", "vec2", None, (0.5, 0.5), 0.0, 1.0),
        ParamInfo("radius", "float", None, (0.25,), 0.02, 0.6),
        ParamInfo("fill", "vec3", None, (0.9, 0.2, 0.1), 0.0, 1.0),
        ParamInfo("back", "vec3", None, (1.0, 1.0, 1.0)),
        ParamInfo("r", "float", 4, (0.1, 0.2, 0.3, 0.4), 0.0, 0.5),
        ParamInfo("col", "vec3", 2, (0.0, 0.1, 0.2, 0.3, 0.4, 0.5), 0.0, 1.0),
    ])


def write_json(tmp_path: Path, text: str, name: str = "p.json") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def load_error(tmp_path: Path, layout: ParamLayout, text: str, *fragments: str) -> str:
    path = write_json(tmp_path, text)
    with pytest.raises(FileError) as info:
        load_params(path, layout)
    assert str(path) in str(info.value)
    for fragment in fragments:
        assert fragment in info.value.message, info.value.message
    return info.value.message


def test_load_valid(tmp_path, layout):
    path = write_json(tmp_path, json.dumps({"radius": 0.3, "center": [0.25, 0.75], "r": [0, 0.1, 0.2, 0.3],
                                            "col": [[1, 0, 0], [0, 1, 0]]}))
    vec, warnings = load_params(path, layout)
    assert warnings == []
    assert vec.dtype == np.float64 and vec.shape == (layout.size,)
    d = layout.values_dict(vec)
    assert d["radius"] == 0.3 and d["center"] == [0.25, 0.75]
    assert d["fill"] == [0.9, 0.2, 0.1]  # left out: keeps its initial value
    assert d["r"] == [0, 0.1, 0.2, 0.3]
    assert d["col"] == [[1, 0, 0], [0, 1, 0]]


def test_load_flat_vector_array(tmp_path, layout):
    vec, _ = load_params(write_json(tmp_path, '{"col": [1, 2, 3, 4, 5, 6]}'), layout)
    assert layout.values_dict(vec)["col"] == [[1, 2, 3], [4, 5, 6]]
    assert layout.values_dict(vec)["back"] == [1, 1, 1]  # unbounded, outside nothing: no warning


def test_load_from_base(tmp_path, layout):
    base = np.arange(layout.size, dtype=np.float64) / 100
    vec, _ = load_params(write_json(tmp_path, '{"radius": 0.5}'), layout, base=base)
    expected = base.copy()
    expected[layout.offsets["radius"]] = 0.5
    np.testing.assert_array_equal(vec, expected)
    assert base[layout.offsets["radius"]] != 0.5  # base is not modified
    with pytest.raises(ValueError):
        load_params(write_json(tmp_path, "{}"), layout, base=np.zeros(3))


def test_load_empty_object(tmp_path, layout):
    vec, warnings = load_params(write_json(tmp_path, "{}"), layout)
    np.testing.assert_array_equal(vec, layout.init_vector())
    assert warnings == []


def test_load_missing_file(tmp_path, layout):
    with pytest.raises(FileError) as info:
        load_params(tmp_path / "nope.json", layout)
    assert "no such file" in info.value.message


def test_load_not_utf8(tmp_path, layout):
    path = tmp_path / "p.json"
    path.write_bytes(b'{"radius": \xff}')
    with pytest.raises(FileError) as info:
        load_params(path, layout)
    assert "UTF-8" in info.value.message


def test_load_invalid_json(tmp_path, layout):
    load_error(tmp_path, layout, '{\n  "radius": 0.3,\n  "center": [0.1 0.2]\n}', "line 3:", "JSON")
    load_error(tmp_path, layout, "", "line 1:1")
    load_error(tmp_path, layout, '{"radius": 0.3,}', "line 1:")


def test_load_top_level_not_object(tmp_path, layout):
    load_error(tmp_path, layout, "[0.5, 0.5]", "JSON object", "a list")
    load_error(tmp_path, layout, "0.5", "JSON object", "a number")
    load_error(tmp_path, layout, "null", "JSON object")


def test_load_unknown_name_suggests(tmp_path, layout):
    msg = load_error(tmp_path, layout, '{"radus": 0.3}', "unknown parameter 'radus'", "did you mean 'radius'")
    assert "radus" in msg


def test_load_unknown_name_lists_known(tmp_path, layout):
    load_error(tmp_path, layout, '{"zzzzzz": 1}', "unknown parameter 'zzzzzz'", "center", "radius")


def test_load_duplicate_key(tmp_path, layout):
    load_error(tmp_path, layout, '{"radius": 0.3, "radius": 0.4}', "'radius'", "more than once")


@pytest.mark.parametrize("value, kind", [('"0.3"', "a string"), ("true", "a boolean"), ("false", "a boolean"),
                                         ("null", "null"), ('{"x": 1}', "an object"), ("[0.3]", "a list")])
def test_load_wrong_type_scalar(tmp_path, layout, value, kind):
    load_error(tmp_path, layout, f'{{"radius": {value}}}', "'radius'", "expected a number", kind)


@pytest.mark.parametrize("value, kind", [('"red"', "a string"), ("true", "a boolean"), ("null", "null"),
                                         ('{"x": 1}', "an object"), ("0.5", "a number")])
def test_load_wrong_type_vector(tmp_path, layout, value, kind):
    load_error(tmp_path, layout, f'{{"fill": {value}}}', "'fill'", "list of 3", kind)


def test_load_wrong_element_type(tmp_path, layout):
    load_error(tmp_path, layout, '{"center": [0.5, "0.5"]}', "'center'", "center.y", "a string")
    load_error(tmp_path, layout, '{"r": [0.1, true, 0.2, 0.3]}', "'r'", "r[1]", "a boolean")
    load_error(tmp_path, layout, '{"col": [[0, 0, 0], [0, null, 0]]}', "'col'", "col[1].y", "null")
    load_error(tmp_path, layout, '{"fill": [[0.1, 0.2, 0.3]]}', "'fill'")


def test_load_wrong_length(tmp_path, layout):
    load_error(tmp_path, layout, '{"fill": [0.1, 0.2]}', "'fill'", "3 numbers", "list of 2")
    load_error(tmp_path, layout, '{"center": [0.1, 0.2, 0.3]}', "'center'", "2 numbers", "list of 3")
    load_error(tmp_path, layout, '{"r": [0.1, 0.2, 0.3]}', "'r'", "4 numbers", "list of 3")
    load_error(tmp_path, layout, '{"col": [1, 2, 3, 4, 5]}', "'col'", "6 numbers", "list of 5")
    load_error(tmp_path, layout, '{"col": [[1, 2, 3]]}', "'col'", "expected 2 elements", "got 1")
    load_error(tmp_path, layout, '{"col": [[1, 2, 3], [4, 5]]}', "'col'", "element 1 has 2 numbers, expected 3")
    load_error(tmp_path, layout, '{"col": [[1, 2, 3], 4, 5, 6]}', "'col'")


@pytest.mark.parametrize("literal, word", [("NaN", "NaN"), ("Infinity", "infinite"), ("-Infinity", "infinite"),
                                           ("1e999", "infinite"), ("-1" + "0" * 400, "infinite")])
def test_load_non_finite(tmp_path, layout, literal, word):
    load_error(tmp_path, layout, f'{{"radius": {literal}}}', "'radius'", word)
    load_error(tmp_path, layout, f'{{"r": [0.1, 0.2, {literal}, 0.3]}}', "'r'", "r[2]", word)
    load_error(tmp_path, layout, f'{{"col": [[0, 0, 0], [0, {literal}, 0]]}}', "'col'", "col[1].y", word)
    load_error(tmp_path, layout, f'{{"col": [0, 0, 0, 0, 0, {literal}]}}', "'col'", "col[1].z", word)


def test_load_out_of_range_warns(tmp_path, layout):
    path = write_json(tmp_path, '{"radius": 0.8, "r": [0.1, -1, 0.7, 0.2], "back": [5, -5, 100], "fill": [0, 1, 0]}')
    vec, warnings = load_params(path, layout)
    assert layout.values_dict(vec)["radius"] == 0.8  # kept, not clipped
    assert layout.values_dict(vec)["r"] == [0.1, -1, 0.7, 0.2]
    assert len(warnings) == 2  # one per parameter; back is unbounded, fill is on its bounds
    radius = next(w for w in warnings if "'radius'" in w)
    assert "0.8" in radius and "[0.02, 0.6]" in radius and "outside" in radius
    r = next(w for w in warnings if "'r'" in w)
    assert "r[1] = -1.0" in r and "[0.0, 0.5]" in r and "1 more" in r


def test_load_accepts_integers(tmp_path, layout):
    vec, _ = load_params(write_json(tmp_path, '{"back": [1, 0, 2]}'), layout)
    assert layout.values_dict(vec)["back"] == [1.0, 0.0, 2.0]


def test_dump_format(layout):
    text = dump_params(layout, layout.init_vector())
    assert text.endswith("}\n") and not text.endswith("\n\n")
    assert list(json.loads(text)) == ["center", "radius", "fill", "back", "r", "col"]
    lines = text.splitlines()
    assert '  "center": [0.5, 0.5],' in lines
    assert '  "radius": 0.25,' in lines
    assert '  "r": [0.1, 0.2, 0.3, 0.4],' in lines
    assert "    [0.0, 0.1, 0.2]," in lines
    assert json.loads(text)["col"] == [[0.0, 0.1, 0.2], [0.3, 0.4, 0.5]]


def test_dump_long_array_wraps(tmp_path):
    many = ParamLayout([ParamInfo("r", "float", 40, tuple(np.linspace(0, 1, 40)), 0.0, 1.0),
                        ParamInfo("q", "vec4", 2, (1 / 3,) * 8)])
    text = dump_params(many, many.init_vector())
    assert max(len(line) for line in text.splitlines()) <= 78 + 20  # vectors stay whole
    assert all(len(line) <= 78 for line in text.splitlines() if "[" not in line)
    assert sum(1 for line in text.splitlines() if line.startswith("    [")) == 2  # one line per vec4
    vec, _ = load_params(write_json(tmp_path, text), many)
    np.testing.assert_array_equal(vec, many.init_vector())


def test_dump_empty_layout(tmp_path):
    empty = ParamLayout([])
    assert dump_params(empty, np.zeros(0)) == "{}\n"
    vec, _ = load_params(write_json(tmp_path, "{}"), empty)
    assert vec.shape == (0,)


def test_dump_rejects_bad_vectors(layout):
    with pytest.raises(ValueError):
        dump_params(layout, np.zeros(3))
    bad = layout.init_vector()
    bad[2] = np.nan
    with pytest.raises(ValueError):
        dump_params(layout, bad)


def test_dump_byte_identical(layout):
    vec = np.random.default_rng(3).normal(size=layout.size)
    first = dump_params(layout, vec)
    assert dump_params(layout, vec.copy()) == first
    assert dump_params(layout, list(vec)) == first
    assert dump_params(layout, vec.astype(np.float64)) == first


def test_save_and_reload_exact(tmp_path, layout):
    vec = np.random.default_rng(4).normal(size=layout.size) * 10.0 ** np.arange(-6, layout.size - 6)
    vec[0] = -0.0
    vec[1] = 5e-324
    vec[2] = 1.7976931348623157e308
    path = tmp_path / "params.json"
    save_params(path, layout, vec)
    assert path.read_text() == dump_params(layout, vec)
    back, _ = load_params(path, layout)
    np.testing.assert_array_equal(back, vec)
    assert np.signbit(back[0])
    assert leftovers(tmp_path) == []


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=18, max_size=18))
def test_dump_load_round_trip_property(tmp_path_factory, values):
    layout = ParamLayout([
        ParamInfo("center", "vec2", None, (0.5, 0.5)),
        ParamInfo("radius", "float", None, (0.25,)),
        ParamInfo("fill", "vec3", None, (0.9, 0.2, 0.1)),
        ParamInfo("r", "float", 6, (0.0,) * 6),
        ParamInfo("col", "vec3", 2, (0.0,) * 6),
    ])
    vec = np.array(values)
    text = dump_params(layout, vec)
    assert dump_params(layout, vec.copy()) == text
    path = tmp_path_factory.mktemp("rt") / "p.json"
    path.write_text(text)
    back, warnings = load_params(path, layout)
    assert warnings == []
    np.testing.assert_array_equal(back, vec)
