"""The rendered frames in the rerun recording: AV1 video (default), JPEG or the PNG files.

``video`` encodes the sequence with SVT-AV1 (through PyAV) as an ``rr.VideoStream``: a
real-time, low-delay stream (one sample per frame, in frame order) with a keyframe every
:data:`VIDEO_KEYFRAME_EVERY` frames, so the viewer seeks by decoding at most that many.
``jpeg`` sends each frame as an ``rr.EncodedImage``; ``png`` sends the PNG files unchanged
(lossless). Where AV1 cannot encode the frames (no encoder, odd width or height), ``video``
falls back to ``jpeg`` and says why.
"""

from __future__ import annotations

import fractions
import os
import sys
import threading
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import numpy as np
import rerun as rr

from .errors import EvalError

ENCODINGS = ("video", "jpeg", "png")
#: JPEG quality of ``jpeg`` images, 1-100.
JPEG_QUALITY = 30
#: AV1 constant rate factor of ``video`` (0-63, lower is better) and the encoder's speed preset.
VIDEO_CRF = 35
VIDEO_PRESET = 13
#: A keyframe every this many frames.
VIDEO_KEYFRAME_EVERY = 30
#: Frames per image chunk: the viewer streams the images in pieces of about this many.
IMAGE_CHUNK_FRAMES = 64
#: Frames read ahead of the AV1 encoder.
READ_AHEAD = 8
AV1_ENCODER = "libsvtav1"


def read_frame(path: Path) -> np.ndarray:
    """The rendered frame as 8-bit grey (H, W) or BGR (H, W, 3)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise EvalError(f"{path} is not a readable image; rerun p3p render into "
                        f"{path.parent.parent}")
    if img.dtype != np.uint8:
        img = (img.astype(np.float64) * (255.0 / np.iinfo(img.dtype).max)).round().astype(np.uint8)
    if img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, :3]
    return img


def image_bytes(path: Path, encoding: str, quality: int = JPEG_QUALITY) -> tuple[bytes, str]:
    """One frame as sent by ``jpeg`` or ``png``: (bytes, media type)."""
    import cv2

    if encoding == "png":
        return path.read_bytes(), "image/png"
    ok, buf = cv2.imencode(".jpg", read_frame(path), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    return buf.tobytes(), "image/jpeg"


def video_unavailable(width: int, height: int) -> str | None:
    """Why ``video`` cannot encode frames of this size here, or None."""
    try:
        import av
    except ImportError:
        return "PyAV (package av) is not installed"
    if AV1_ENCODER not in av.codecs_available:
        return f"this PyAV build has no {AV1_ENCODER} encoder"
    if width % 2 or height % 2:
        return f"AV1 in 4:2:0 needs an even width and height, the frames are {width}x{height}"
    return None


def encode_av1(paths: list[Path], width: int, height: int, crf: int = VIDEO_CRF,
               readers: ThreadPoolExecutor | None = None,
               stop: threading.Event | None = None) -> list[tuple[int, bytes, bool]] | None:
    """Encode the frames in ``paths`` as low-delay AV1, reading ahead on ``readers``; None if
    ``stop`` is set before the end.

    Returns one (frame position, sample, is keyframe) per frame, in frame order; each sample is
    the frame's OBUs in the low-overhead bitstream format, keyframes with a sequence header."""
    import av

    ahead: deque[Future] = deque()
    pending = iter(paths)

    def next_frame() -> np.ndarray:
        while len(ahead) < READ_AHEAD:
            path = next(pending, None)
            if path is None:
                break
            ahead.append(readers.submit(read_frame, path) if readers else _done(read_frame(path)))
        return ahead.popleft().result()

    os.environ.setdefault("SVT_LOG", "1")           # errors only, no banner per encoder
    codec = av.CodecContext.create(AV1_ENCODER, "w")
    codec.width, codec.height, codec.pix_fmt = width, height, "yuv420p"
    codec.time_base = fractions.Fraction(1, 30)     # only orders the frames
    codec.options = {"crf": str(int(crf)), "preset": str(VIDEO_PRESET),
                     # low delay, real-time tools, one encoder thread (the other core logs)
                     "svtav1-params": f"keyint={VIDEO_KEYFRAME_EVERY}:pred-struct=1:rtc=1:"
                                      "enable-tf=0:lp=1"}
    packets = []
    for k in range(len(paths)):
        if stop is not None and stop.is_set():
            return None
        img = next_frame()
        if img.shape[:2] != (height, width):
            raise EvalError(f"frame {k} is {img.shape[1]}x{img.shape[0]}, the first was "
                            f"{width}x{height}; a sequence's frames share one size")
        frame = av.VideoFrame.from_ndarray(img, format="gray" if img.ndim == 2 else "bgr24")
        frame = frame.reformat(format="yuv420p")
        frame.pts = k
        packets += codec.encode(frame)
    packets += codec.encode(None)
    samples = [(int(p.pts), bytes(p), bool(p.is_keyframe)) for p in packets]
    if [s[0] for s in samples] != list(range(len(paths))):
        raise EvalError(f"the AV1 encoder returned {len(samples)} samples out of frame order "
                        f"for {len(paths)} frames; log with --images jpeg")
    return samples


def _done(value) -> Future:
    f: Future = Future()
    f.set_result(value)
    return f


class ImageSender:
    """Encodes a sequence's frames on worker threads from construction on, and sends them to
    the recording with :meth:`send` (the encoding overlaps the rest of the logging)."""

    def __init__(self, paths: list[Path], encoding: str = "video",
                 jpeg_quality: int = JPEG_QUALITY, video_crf: int = VIDEO_CRF):
        if encoding not in ENCODINGS:
            raise EvalError(f"images are sent as one of {', '.join(ENCODINGS)}, "
                            f"not {encoding!r}")
        if not 1 <= int(jpeg_quality) <= 100:
            raise EvalError(f"the JPEG quality must be 1 to 100, got {jpeg_quality}")
        if not 0 <= int(video_crf) <= 63:
            raise EvalError(f"the AV1 rate factor must be 0 to 63, got {video_crf}")
        self.paths, self.note = list(paths), None
        self.pool = ThreadPoolExecutor(max_workers=max(1, min(4, os.cpu_count() or 1)))
        self.readers = ThreadPoolExecutor(max_workers=1)
        self.stop = threading.Event()
        if encoding == "video" and self.paths:
            first = read_frame(self.paths[0])
            height, width = first.shape[:2]
            why = video_unavailable(width, height)
            if why:
                self.note = f"images sent as JPEG, not AV1 video: {why}"
                encoding = "jpeg"
        self.encoding = encoding
        if encoding == "video" and self.paths:
            self.jobs = [self.pool.submit(encode_av1, self.paths, width, height, int(video_crf),
                                          self.readers, self.stop)]
        else:
            self.jobs = [self.pool.submit(image_bytes, p, encoding, int(jpeg_quality))
                         for p in self.paths]

    def send(self, rec, frames, entity: str, bar) -> None:
        """Send every frame to ``entity`` on ``frames``' timelines (eval.rerun_log._Frames),
        in pieces of IMAGE_CHUNK_FRAMES, updating the progress ``bar``."""
        if self.note:
            print(f"note: {self.note}", file=sys.stderr)
        if self.encoding == "video":
            samples = self.jobs[0].result() if self.jobs else []
            rec.log(entity, rr.VideoStream(codec=rr.VideoCodec.AV1), static=True)
            for a in range(0, len(samples), IMAGE_CHUNK_FRAMES):
                piece = samples[a:a + IMAGE_CHUNK_FRAMES]
                frames.send(rec, entity, rr.VideoStream.columns(
                    sample=[s for _, s, _ in piece], is_keyframe=[k for *_, k in piece]),
                    where=np.array([k for k, _, _ in piece]))
                bar.update(len(piece))
            return
        for a in range(0, len(self.jobs), IMAGE_CHUNK_FRAMES):
            encoded = [f.result() for f in self.jobs[a:a + IMAGE_CHUNK_FRAMES]]
            frames.send(rec, entity, rr.EncodedImage.columns(
                blob=[b for b, _ in encoded], media_type=[m for _, m in encoded]),
                where=np.arange(a, a + len(encoded)))
            bar.update(len(encoded))

    def close(self) -> None:
        """Stop encoding (what is still to do is dropped) and release the threads."""
        self.stop.set()
        for f in self.jobs:
            f.cancel()
        self.pool.shutdown(wait=True)
        self.readers.shutdown(wait=True)
