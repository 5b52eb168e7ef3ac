#!/usr/bin/env python3
"""Writes the seed inputs of fuzz_detect (corpus/detect/) in its input layout (see fuzz_detect.cpp).

Usage: make_detect_seeds.py OUTPUT_FOLDER
"""
import os
import struct
import sys

HEADER = 204


class Seed:
    def __init__(self):
        self.b = bytearray(HEADER)
        self.pos = 0

    def seek(self, offset):
        self.pos = offset

    def u8(self, v):
        self.b[self.pos] = v & 0xFF
        self.pos += 1

    def u16(self, v):
        self.u8(v)
        self.u8(v >> 8)

    def range(self, lo, hi, v):
        self.u16(round((v - lo) / (hi - lo) * 65535))

    def raw(self, v):
        for x in struct.pack("<d", v):
            self.u8(x)


def seed(config, encoding, width, height, pad, tag=None, noise=0, roi=None, camera=None, size=0.2, corners=None,
         pixels=b""):
    """tag: (id, four (x, y) corners as fractions of the image); camera: (raw, model index, fx, fy, cx, cy, D)."""
    s = Seed()
    flags = encoding | (16 if roi else 0) | (32 if camera else 0) | (128 if tag else 0) | 8
    s.u8(config)
    s.u8(flags)
    s.u16(width)
    s.u16(height)
    s.u8(pad)
    if tag:
        s.u16(tag[0])
        for x, y in tag[1]:
            s.range(-0.25, 1.25, x)
            s.range(-0.25, 1.25, y)
        s.u8(noise)
    if roi:
        s.seek(26)
        x, y, w, h = roi
        s.u16(x + 1000)
        s.u16(y + 1000)
        s.u16(w)
        s.u16(h)
    if camera:
        raw, model, fx, fy, cx, cy, d = camera
        s.seek(34)
        s.u8(1 if raw else 0)
        s.u8(model)
        s.u8(len(d))
        for v, lo, hi in ((fx, 1, 2000), (fy, 1, 2000), (cx, -0.5 * width, 1.5 * width), (cy, -0.5 * height,
                                                                                             1.5 * height)):
            s.raw(v) if raw else s.range(lo, hi, v)
        for v in d:
            s.raw(v) if raw else s.range(-0.6, 0.6, v)
    s.seek(134)
    s.range(0.0, 2.0, size)
    if corners:
        raw, pts, bits = corners
        s.u8(1 if raw else 0)
        for x, y in pts:
            if raw:
                s.raw(x)
                s.raw(y)
            else:
                s.range(-10.0, width + 10.0, x)
                s.range(-10.0, height + 10.0, y)
        s.u8(bits)
    return bytes(s.b) + pixels


def main():
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    upright = [(0.3, 0.2), (0.7, 0.2), (0.7, 0.8), (0.3, 0.8)]
    tilted = [(0.25, 0.3), (0.7, 0.2), (0.8, 0.75), (0.2, 0.8)]
    gradient = bytes(range(0, 256, 4))
    seeds = {
        "mono8_tag.bin": seed(0, 0, 160, 120, 3, (5, upright), noise=20, size=0.224, pixels=gradient,
                              corners=(False, [(48, 24), (112, 24), (112, 96), (48, 96)], 8)),
        "bgr8_tag_roi_plumb_bob.bin": seed(1, 2, 200, 150, 1, (42, tilted), noise=40, roi=(20, 10, 170, 130),
                                           camera=(False, 1, 400, 410, 100, 75, [-0.2, 0.05, 0.001, -0.001, 0.0]),
                                           pixels=bytes([200, 60, 130, 90])),
        "mono16_tag16h5.bin": seed(3, 1, 96, 96, 0, (7, upright), noise=10, pixels=bytes([128])),
        "rgba8_equidistant.bin": seed(0, 5, 128, 128, 5, (100, tilted), camera=(False, 3, 300, 300, 64, 64,
                                                                                 [0.05, -0.01, 0.002, 0.0]),
                                      pixels=bytes([255, 0])),
        "rgb8_raw_camera_nan.bin": seed(0, 3, 64, 48, 2, (1, upright), camera=(True, 1, float("nan"), 1e308, 0.0,
                                                                              -0.0, [float("inf")] * 5),
                                        corners=(True, [(float("nan"), 0.0), (1e308, -1e308), (5e-324, 3.0),
                                                        (10.0, 10.0)], 0)),
        "bgra8_noise_no_tag.bin": seed(2, 4, 320, 240, 7, None, pixels=bytes((i * 7919) % 251 for i in range(509))),
        "mono8_circle21h7.bin": seed(4, 0, 120, 120, 0, (3, upright), noise=5, pixels=bytes([90, 170])),
        "mono8_standard41h12.bin": seed(5, 0, 240, 180, 13, (2000, tilted), noise=30, pixels=gradient),
        "thin_and_tiny.bin": seed(0, 0, 1, 320, 0, (0, upright)),
        "empty.bin": b"",
    }
    for name, data in seeds.items():
        with open(os.path.join(out, name), "wb") as f:
            f.write(data)


if __name__ == "__main__":
    main()
