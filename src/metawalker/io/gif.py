"""Looping GIFs written frame by frame, atomically: a reader sees the old file or the new one."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

from PIL import GifImagePlugin, Image

from metawalker.io.files import atomic_path


class GifWriter:
    """A looping GIF written frame by frame: memory stays flat however long the animation.

    Frames are palette images of one size and palette (what
    :meth:`metawalker.sim.stickfigure.StickFigureRenderer.draw` gives). The
    file is written beside ``path`` (:func:`metawalker.io.files.atomic_path`)
    and renamed into place by :meth:`close`; use as a context manager.

    :param path: the ``.gif`` file.
    :param fps: frames per second.
    """

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        self._stack = contextlib.ExitStack()
        self.tmp = self._stack.enter_context(atomic_path(self.path, suffix=".tmp"))
        self._fh = self._stack.enter_context(open(self.tmp, "wb"))  # noqa: SIM115 - closed in close()
        self.duration_ms = max(20, round(1000.0 / fps))
        self.frames = 0

    def add(self, image: Image.Image) -> None:
        """Append one frame."""
        if self.frames == 0:
            header, _ = GifImagePlugin.getheader(image, None, {"loop": 0})
            for chunk in header:
                self._fh.write(chunk)
            self._fh.write(b"!\xff\x0bNETSCAPE2.0\x03\x01\x00\x00\x00")  # loop forever
        for chunk in GifImagePlugin.getdata(image, duration=self.duration_ms, disposal=1):
            self._fh.write(chunk)
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and put it in place."""
        if self.frames == 0:
            self.abort()
            raise ValueError("no frames to write")
        self._fh.write(b";")
        self._stack.close()
        return self.path

    def abort(self) -> None:
        """Drop the half-written file."""
        self._stack.__exit__(RuntimeError, RuntimeError("animation aborted"), None)

    def __enter__(self) -> GifWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
