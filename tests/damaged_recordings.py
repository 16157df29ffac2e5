"""Damaged and crafted recordings for the hostile-input tests, made from a good one.

:func:`rewrite` reads a recording made by khsim's own recorder and writes it again with
the ``mcap`` package's writer (zstd chunks, every index), changing what a test asks for:
an attachment's bytes, a metadata value, messages (a function of topic and payload), or
extra messages. :func:`cut` drops the summary and footer, as a killed writer leaves it.
:func:`bomb_frame` is a small zstd frame that inflates to hundreds of megabytes.
"""

from __future__ import annotations

import functools
import random
from collections.abc import Callable
from pathlib import Path
from typing import Any

import zstandard
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

Edit = Callable[[str, bytes], bytes | None]  # new payload, or None to drop the message
BOMB_BYTES = 600 * 2**20


def rewrite(
    src: Path,
    dst: Path,
    *,
    attachments: dict[str, bytes] | None = None,
    metadata: dict[str, dict[str, str]] | None = None,
    edit: Edit | None = None,
    extra: list[tuple[str, float, bytes]] = (),
    chunk_size: int = 1024 * 1024,
    compression: CompressionType = CompressionType.ZSTD,
) -> Path:
    """``src`` written again to ``dst`` with the changes asked for (see the module doc);
    ``extra`` messages ``(topic, t, payload)`` go on existing channels, at the end;
    ``compression``: the chunks' (``NONE`` leaves every message's JSON as it is on disk,
    where a flipped bit lands in a field and not in a compressed stream)."""
    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metas = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        atts = [(a.name, a.media_type, bytes(a.data)) for a in reader.iter_attachments()]
        messages = [
            (c.topic, m.log_time, bytes(m.data))
            for _s, c, m in reader.iter_messages(log_time_order=False)
        ]
    with open(dst, "wb") as out:
        w = Writer(out, chunk_size=chunk_size, compression=compression)
        w.start(profile="khsim", library="khsim tests")
        channel_ids = {}
        for cid, ch in summary.channels.items():
            sc = summary.schemas[ch.schema_id]
            schema_id = w.register_schema(sc.name, sc.encoding, sc.data)
            channel_ids[ch.topic] = w.register_channel(
                ch.topic, ch.message_encoding, schema_id, dict(ch.metadata)
            )
            del cid
        for name, data in metas:
            w.add_metadata(name, {**data, **(metadata or {}).get(name, {})})
        for name, media, data in atts:
            data = (attachments or {}).get(name, data)
            w.add_attachment(0, 0, name, media, data)
        for topic, ns, data in messages:
            payload = data if edit is None else edit(topic, data)
            if payload is not None:
                w.add_message(channel_ids[topic], ns, payload, ns)
        for topic, t, payload in extra:
            ns = round(t * 1e9)
            w.add_message(channel_ids[topic], ns, payload, ns)
        w.finish()
    return dst


def cut(path: Path, dst: Path) -> Path:
    """``path`` without its summary and footer (a writer killed after its last chunk)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        footer_start = _summary_start(reader)
        f.seek(0)
        data = f.read(footer_start)
    dst.write_bytes(data)
    return dst


def _summary_start(reader: Any) -> int:
    from mcap.reader import FOOTER_SIZE
    from mcap.records import Footer
    from mcap.stream_reader import MAGIC_SIZE, StreamReader

    reader._stream.seek(-(FOOTER_SIZE + MAGIC_SIZE), 2)  # the footer record
    footer = next(StreamReader(reader._stream, skip_magic=True).records)
    assert isinstance(footer, Footer)
    return footer.summary_start


def flip_bits(data: bytes, flips: int, seed: int) -> bytes:
    """``data`` with ``flips`` bits flipped at places drawn with ``seed``."""
    rng = random.Random(seed)
    out = bytearray(data)
    for _ in range(flips):
        k = rng.randrange(len(out) * 8)
        out[k // 8] ^= 1 << (k % 8)
    return bytes(out)


@functools.cache
def bomb_frame(declare_size: bool = True) -> bytes:
    """A zstd frame of :data:`BOMB_BYTES` zero bytes (a few KB), built in 1 MiB pieces;
    ``declare_size``: whether its header states the size."""
    c = zstandard.ZstdCompressor(level=1, write_content_size=declare_size)
    obj = c.compressobj(size=BOMB_BYTES if declare_size else -1)
    block = bytes(2**20)
    parts = [obj.compress(block) for _ in range(BOMB_BYTES // len(block))]
    return b"".join(parts) + obj.flush()


MARKER = b"khsim-test-bomb"


def bomb_recording(src: Path, dst: Path, *, declare_size: bool, record_size: int | None) -> Path:
    """``src`` with one more chunk whose data is :func:`bomb_frame`: its record says
    ``record_size`` bytes uncompressed (``None``: the true size of what it replaced),
    its frame declares :data:`BOMB_BYTES` or nothing. Written by the ``mcap`` writer, its
    compressor and chunk record swapped for the one chunk."""
    import mcap.writer as mw

    bomb = bomb_frame(declare_size)
    real_zstd, real_chunk = mw.zstandard, mw.Chunk

    class _Zstd:
        @staticmethod
        def compress(data: bytes) -> bytes:
            return bomb if MARKER in data else real_zstd.compress(data)

    def _chunk(**kw: Any) -> Any:
        if kw["data"] is bomb and record_size is not None:
            kw["uncompressed_size"] = record_size
        return real_chunk(**kw)

    payload = b'{"name": "khsim.test", "message": "%s", "level": 2}' % MARKER
    mw.zstandard, mw.Chunk = _Zstd, _chunk
    try:
        return rewrite(src, dst, extra=[("/log", 0.5, payload)], chunk_size=1)
    finally:
        mw.zstandard, mw.Chunk = real_zstd, real_chunk
