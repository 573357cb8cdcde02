#!/usr/bin/env python3
"""Writes bumpbake's bundled fixtures (standard library only, so it runs anywhere).

fixtures/sine-16bit.png     256 x 256, 16-bit grey, h = 0.5 + 0.5 sin(2 pi 4 x / 256) sin(2 pi 4 y / 256)
                            (tileable: whole periods on both axes)
fixtures/gaussian-8bit.png  128 x 128, 8-bit grey, h = exp(-r^2 / (2 * 20^2)) centred
"""
import math
import struct
import zlib
from pathlib import Path


def png(path, width, height, bits, value):
    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    top = (1 << bits) - 1
    rows = bytearray()
    for y in range(height):
        rows.append(0)
        for x in range(width):
            q = min(top, max(0, int(math.floor(value(x, y) * top + 0.5))))
            rows += struct.pack(">H", q) if bits == 16 else bytes([q])
    data = b"\x89PNG\r\n\x1a\n"
    data += chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, bits, 0, 0, 0, 0))
    data += chunk(b"IDAT", zlib.compress(bytes(rows), 9))
    data += chunk(b"IEND", b"")
    Path(path).write_bytes(data)


root = Path(__file__).resolve().parent.parent / "fixtures"
root.mkdir(exist_ok=True)
png(root / "sine-16bit.png", 256, 256, 16,
    lambda x, y: 0.5 + 0.5 * math.sin(2 * math.pi * 4 * (x + 0.5) / 256) * math.sin(2 * math.pi * 4 * (y + 0.5) / 256))
png(root / "gaussian-8bit.png", 128, 128, 8,
    lambda x, y: math.exp(-((x - 63.5) ** 2 + (y - 63.5) ** 2) / (2 * 20.0 ** 2)))
