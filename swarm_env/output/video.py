"""Video files from rendered frames (the only module of swarm_env that writes videos).

``.mp4`` goes through imageio's FFMPEG plugin (the ``imageio-ffmpeg`` binary, H.264 /
yuv420p, playable everywhere); ``.gif`` through imageio's Pillow plugin.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from types import TracebackType
from typing import Any

import imageio.v2 as iio2
import imageio.v3 as iio3
import numpy as np
from numpy.typing import ArrayLike

from swarm_env.errors import CallOrderError, InvalidValueError, MissingFileError

__all__ = ["ALLOWED_SUFFIXES", "VideoWriter"]

#: File suffixes VideoWriter can write.
ALLOWED_SUFFIXES = (".mp4", ".gif")


class VideoWriter:
    """Write RGB frames to an ``.mp4`` or ``.gif`` file.

    Use it as a context manager: the file is finalised in ``__exit__`` even when the body
    raises, so a run that fails part-way still leaves a playable video of the frames
    appended so far (a process killed hard, e.g. SIGKILL, cannot finalise an mp4).

    Parameters
    ----------
    path : str or pathlib.Path
        Output file; the suffix picks the format. Its directory must exist.
    fps : float
        Frames per second (> 0).

    Raises
    ------
    ValueError
        If the suffix is not one of ``.mp4``, ``.gif`` or ``fps`` is not positive.
    FileNotFoundError
        If the output directory does not exist.

    Notes
    -----
    * mp4: H.264 in yuv420p needs even frame sizes. Odd-sized frames are padded by one
      replicated row/column instead of letting imageio rescale every frame to a multiple
      of 16 (``macro_block_size=1``), so 480 x 360 frames are stored pixel for pixel.
    * gif: frames are kept in memory and encoded on close (Pillow writes GIFs in one go);
      the frame duration is ``1000 / fps`` ms, rounded by GIF to 10 ms. Pillow merges
      identical consecutive frames into one longer frame.
    * The writer is opened on the first :meth:`append`; closing without frames writes no
      file.
    """

    def __init__(self, path: str | Path, fps: float) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in ALLOWED_SUFFIXES:
            raise InvalidValueError(
                f"unsupported video suffix {self.path.suffix!r} in {str(path)!r}; "
                f"allowed: {', '.join(ALLOWED_SUFFIXES)}"
            )
        try:
            rate = float(fps)
        except (TypeError, ValueError):
            raise InvalidValueError(f"fps must be a positive number, got {fps!r}") from None
        if not math.isfinite(rate) or rate <= 0.0:
            raise InvalidValueError(f"fps must be a positive number, got {fps!r}")
        if not self.path.parent.is_dir():
            raise MissingFileError(f"output directory does not exist: {self.path.parent}")
        self.fps = rate
        self.suffix = suffix
        self._writer: Any = None
        self._shape: tuple[int, int] | None = None
        self._frames = 0
        self._closed = False

    @property
    def frames_written(self) -> int:
        """Number of frames appended so far."""
        return self._frames

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` has been called."""
        return self._closed

    def append(self, frame: ArrayLike) -> None:
        """Add one frame.

        Parameters
        ----------
        frame : (H, W, 3) uint8 array
            RGB image (an alpha channel, (H, W, 4), is dropped). Every frame must have the
            size of the first.

        Raises
        ------
        ValueError
            If the frame is not uint8 (H, W, 3|4) or its size differs from the first frame.
        RuntimeError
            If the writer is closed.
        """
        if self._closed:
            raise CallOrderError(f"VideoWriter for {self.path} is closed")
        image = np.asarray(frame)
        if image.dtype != np.uint8:
            raise InvalidValueError(
                f"frame must be a uint8 array, got dtype {image.dtype}; "
                "convert e.g. with (frame * 255).astype(np.uint8)"
            )
        if image.ndim != 3 or image.shape[2] not in (3, 4):
            raise InvalidValueError(
                f"frame must have shape (H, W, 3) or (H, W, 4), got {image.shape}"
            )
        image = image[:, :, :3]
        if self._shape is None:
            self._shape = (image.shape[0], image.shape[1])
        elif image.shape[:2] != self._shape:
            raise InvalidValueError(
                f"frame size {image.shape[:2]} differs from the first frame's {self._shape}"
            )
        if self._writer is None:
            self._writer = self._open()
        if self.suffix == ".mp4":
            pad_rows, pad_cols = image.shape[0] % 2, image.shape[1] % 2
            if pad_rows or pad_cols:
                image = np.pad(image, ((0, pad_rows), (0, pad_cols), (0, 0)), mode="edge")
            self._writer.append_data(np.ascontiguousarray(image))
        else:
            self._writer.write(image, duration=1000.0 / self.fps, loop=0)
        self._frames += 1

    def close(self) -> None:
        """Finalise the file. Safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.close()

    def _open(self) -> Any:
        if self.suffix == ".mp4":
            return iio2.get_writer(
                self.path,
                format="FFMPEG",
                mode="I",
                fps=self.fps,
                codec="libx264",
                pixelformat="yuv420p",
                macro_block_size=1,
                ffmpeg_log_level="error",
            )
        return iio3.imopen(self.path, "w", plugin="pillow")

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
            return
        # Keep the frames written so far, and let the original exception propagate rather
        # than an error from finalising the file.
        try:
            self.close()
        except Exception as close_error:
            warnings.warn(
                f"could not finalise {self.path} after an error: {close_error}",
                UserWarning,
                stacklevel=2,
            )

    def __del__(self) -> None:
        # A writer dropped without close() still finalises its file.
        try:
            self.close()
        except Exception:
            pass

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"VideoWriter({str(self.path)!r}, fps={self.fps}, frames={self._frames}, {state})"
