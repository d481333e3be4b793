"""Frames and frame sources: a folder of PNGs, a zip of them, or in-memory arrays.

Sensor naming ``[YYYY-MM-DD HH-MM-SS-mmm].png`` gives the timestamps; other names are sorted
(naturally: ``f2`` before ``f10``) and spaced at the configured frame rate.
"""

from __future__ import annotations

import math
import numbers
import re
import struct
import sys
import warnings
import zipfile
import zlib
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import TextIO

import cv2
import numpy as np
from numpy.typing import NDArray

from pipeline.config import ConfigFileError, SensorConfig, load_mapping, validate_mapping

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
DEFAULT_MAX_PIXELS = 4_000_000
SENSOR_NAME_RE = re.compile(
    r"^\[(\d{4})-(\d{2})-(\d{2}) (\d{2})-(\d{2})-(\d{2})-(\d{3})\]\.png$", re.IGNORECASE
)


class FrameError(ValueError):
    """A frame could not be used; the message names the file and what was expected."""


class FrameDecodeError(FrameError):
    """The file is not a decodable PNG."""


class FrameSizeError(FrameError):
    """The decoded image does not have the sensor configuration's size."""


class FrameTypeError(FrameError):
    """An in-memory image is not a 2-D uint8 gray array (wrong dtype or number of axes)."""


class FrameTimeError(FrameError):
    """A frame's time is not a finite number of seconds, or not after the previous frame's."""


def frame_label(name: str, index: int) -> str:
    """How errors name a frame: its file name, else ``frame <index>``."""
    return name or f"frame {index}"


def check_gray_image(image: object, label: str, sensor: SensorConfig) -> NDArray[np.uint8]:
    """``image`` as the (H, W) uint8 array the detector takes, or a `FrameError` naming
    ``label`` and what was expected: `FrameTypeError` for a dtype other than uint8 or other
    than 2 axes (a colour (H, W, 3) array included: convert it with `to_gray_u8` or
    `ArraySource`), `FrameSizeError` for another (H, W) than the sensor's."""
    arr = np.asarray(image)
    want = f"a 2-D ({sensor.height}, {sensor.width}) uint8 gray image"
    if arr.ndim != 2:
        hint = (
            " (a colour image: convert it with pipeline.frames.to_gray_u8, which takes OpenCV's "
            "BGR / BGRA channel order)" if arr.ndim == 3 else ""
        )
        raise FrameTypeError(f"{label}: image has shape {arr.shape}, expected {want}{hint}")
    if arr.shape != (sensor.height, sensor.width):
        raise FrameSizeError(
            f"{label}: image is {arr.shape[1]} x {arr.shape[0]} px, expected {sensor.width} x "
            f"{sensor.height} px for sensor config {sensor.name!r}"
        )
    if arr.dtype != np.uint8:
        hint = " (scale a [0, 1] float image by 255 first)" if arr.dtype.kind == "f" else ""
        raise FrameTypeError(f"{label}: image dtype {arr.dtype}, expected uint8 gray levels 0-255{hint}")
    return arr


def check_frame_time(t: float, label: str, previous: float | None = None) -> None:
    """`FrameTimeError` naming ``label`` unless ``t`` is a finite number of seconds after
    ``previous`` (None: the first frame)."""
    if not isinstance(t, numbers.Real) or isinstance(t, bool) or not math.isfinite(t):
        raise FrameTimeError(f"{label}: time {t!r} s, expected a finite number of seconds")
    if previous is not None and not t > previous:
        raise FrameTimeError(
            f"{label}: time {float(t):g} s is not after the previous frame's {float(previous):g} s "
            "(frames must come in increasing time order)"
        )


class FrameConversionWarning(UserWarning):
    """A frame was converted (colour to gray, 16-bit to 8-bit) on load.

    ``kind`` names the source format ("RGB", "RGBA", "palette", "gray+alpha", "colour
    (3-channel)", "colour (4-channel)" or "16-bit") and ``name`` the frame; ``str()`` is the
    full message, e.g. "f.png: RGB image converted to grayscale".
    """

    def __init__(self, message: str, kind: str = "", name: str = ""):
        super().__init__(message)
        self.kind = kind
        self.name = name

    @staticmethod
    def target(kind: str) -> str:
        """What a frame of this kind becomes: "8-bit" (16-bit frames) or "grayscale"."""
        return "8-bit" if kind == "16-bit" else "grayscale"

    @classmethod
    def of(cls, name: str, kind: str) -> FrameConversionWarning:
        """The warning for frame ``name`` of this kind: "f.png: RGB image converted to grayscale"."""
        return cls(f"{name}: {kind} image converted to {cls.target(kind)}", kind, name)

    @property
    def summary(self) -> str:
        """What the conversion did, without the frame name: "RGB, converted to grayscale"."""
        return f"{self.kind}, converted to {self.target(self.kind)}"


# PNG IHDR colour types (what a frame was before decoding) -> the words used in notes
PNG_COLOUR_KINDS = {2: "RGB", 3: "palette", 4: "gray+alpha", 6: "RGBA"}


@dataclass(frozen=True)
class Frame:
    """One sensor image.

    Attributes:
        index: position of the frame in its source, from 0.
        t: seconds since the first frame of the source.
        image: uint8 array of shape (H, W); row 0 nearest the sensor.
        name: file name (or a synthetic name for in-memory frames).
        timestamp: wall-clock time from the sensor file name, when known.
    """

    index: int
    t: float
    image: NDArray[np.uint8] = field(repr=False)
    name: str = ""
    timestamp: datetime | None = None

    def __post_init__(self) -> None:
        # a NaN time would pass every later ordering check (t <= nan is False) and lose tracks
        check_frame_time(self.t, frame_label(self.name, self.index))


def _sensor_name_parts(name: str) -> tuple[datetime | None, str | None] | None:
    """None when ``name`` is not in the sensor's pattern, else (its datetime, None) or, for an
    impossible date or time, (None, why: "month must be in 1..12")."""
    m = SENSOR_NAME_RE.match(Path(name).name)
    if not m:
        return None
    y, mo, d, h, mi, s, ms = (int(g) for g in m.groups())
    try:
        return datetime(y, mo, d, h, mi, s, ms * 1000), None
    except ValueError as exc:
        return None, str(exc)


def parse_sensor_timestamp(name: str) -> datetime | None:
    """``[2025-06-01 12-30-05-250].png`` -> datetime, or None when the name is not sensor style
    (or is, but holds an impossible date: see `sensor_name_date_error`)."""
    parts = _sensor_name_parts(name)
    return None if parts is None else parts[0]


def sensor_name_date_error(name: str) -> str | None:
    """Why a sensor-style name's date/time is impossible ("month must be in 1..12"), or None
    when the name is not sensor style or its date is valid."""
    parts = _sensor_name_parts(name)
    return None if parts is None else parts[1]


def sensor_name(ts: datetime) -> str:
    """The sensor software's file name for a timestamp."""
    return f"[{ts:%Y-%m-%d %H-%M-%S}-{ts.microsecond // 1000:03d}].png"


def png_dimensions(data: bytes, name: str) -> tuple[int, int, int, int]:
    """Read (width, height, bit_depth, colour_type) from the PNG header without decoding."""
    if len(data) == 0:
        raise FrameDecodeError(f"{name}: empty file (0 bytes), expected a PNG image")
    if not data.startswith(PNG_SIGNATURE):
        raise FrameDecodeError(f"{name}: not a PNG file (bad signature)")
    if len(data) < 33 or data[12:16] != b"IHDR":
        raise FrameDecodeError(f"{name}: truncated PNG (no complete IHDR header)")
    width, height, depth, colour = struct.unpack(">IIBB", data[16:26])
    return int(width), int(height), int(depth), int(colour)


def decode_png(
    data: bytes,
    name: str,
    sensor: SensorConfig | None = None,
    max_pixels: int = DEFAULT_MAX_PIXELS,
) -> NDArray[np.uint8]:
    """Decode PNG bytes into a uint8 (H, W) grayscale array.

    RGB/RGBA are converted to gray and 16-bit to 8-bit, each with a `FrameConversionWarning`.
    Raises `FrameDecodeError` (naming ``name``) for anything undecodable or above ``max_pixels``,
    and `FrameSizeError` when ``sensor`` is given and the size differs from it.
    """
    width, height, _depth, colour = png_dimensions(data, name)
    if width * height > max_pixels:
        raise FrameDecodeError(
            f"{name}: image of {width} x {height} px exceeds the pixel limit of {max_pixels}"
        )
    if sensor is not None and (width, height) != (sensor.width, sensor.height):
        raise FrameSizeError(
            f"{name}: image is {width} x {height} px, expected {sensor.width} x {sensor.height} px "
            f"for sensor config '{sensor.name}'"
        )
    buf = np.frombuffer(data, dtype=np.uint8)
    img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FrameDecodeError(f"{name}: PNG data could not be decoded (truncated or corrupt)")
    return to_gray_u8(img, name, PNG_COLOUR_KINDS.get(colour))


def _warn_conversion(name: str, kind: str) -> None:
    warnings.warn(FrameConversionWarning.of(name, kind), stacklevel=4)


def to_gray_u8(img: NDArray[np.generic], name: str, colour_kind: str | None = None) -> NDArray[np.uint8]:
    """Convert a decoded image (gray/RGB/RGBA, 8 or 16 bit) to uint8 (H, W), warning on conversion.

    ``colour_kind``: what the source file was ("palette", "gray+alpha", ... from its PNG header)
    for the warning; without it a 3/4-channel image is described as "colour (3-channel)" etc.
    """
    out = np.asarray(img)
    if out.dtype == np.uint16:
        _warn_conversion(name, "16-bit")
        out = (out >> 8).astype(np.uint8)
    elif out.dtype != np.uint8:
        raise FrameDecodeError(f"{name}: unsupported pixel type {out.dtype}, expected 8 or 16 bit")
    if out.ndim == 3:
        channels = out.shape[2]
        if channels == 1:
            out = out[:, :, 0]
        elif channels in (3, 4):
            _warn_conversion(name, colour_kind or f"colour ({channels}-channel)")
            code = cv2.COLOR_BGRA2GRAY if channels == 4 else cv2.COLOR_BGR2GRAY
            out = cv2.cvtColor(out, code)
        else:
            raise FrameDecodeError(f"{name}: {channels} channels, expected 1, 3 or 4")
    elif out.ndim != 2:
        raise FrameDecodeError(f"{name}: image has {out.ndim} dimensions, expected 2")
    return np.ascontiguousarray(out, dtype=np.uint8)


@contextmanager
def conversion_notes(file: TextIO | None = None) -> Iterator[None]:
    """Collect the `FrameConversionWarning` raised inside and, at the end, write one line per
    kind of conversion to ``file`` (default stderr) instead of a Python warning per frame:
    "note: 20 frames were RGB, converted to grayscale (first: NAME)". Other warnings pass."""
    counts: dict[str, int] = {}
    first: dict[str, str] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("always", FrameConversionWarning)
        previous = warnings.showwarning

        def show(
            message: Warning | str,
            category: type[Warning],
            filename: str,
            lineno: int,
            file: TextIO | None = None,
            line: str | None = None,
        ) -> None:
            if isinstance(message, FrameConversionWarning):
                key = message.summary if message.kind else str(message)
                counts[key] = counts.get(key, 0) + 1
                first.setdefault(key, message.name)
            else:
                previous(message, category, filename, lineno, file, line)

        warnings.showwarning = show
        try:
            yield
        finally:
            out = file if file is not None else sys.stderr
            for key, n in counts.items():
                name = first[key]
                where = (f" (first: {name})" if n > 1 else f" ({name})") if name else ""
                print(f"note: {n} frame{'s were' if n > 1 else ' was'} {key}{where}", file=out)


def encode_png(image: NDArray[np.uint8]) -> bytes:
    """Encode a uint8 (H, W) array as PNG bytes (deterministic)."""
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 6])
    if not ok:
        raise FrameError("could not encode image as PNG")
    return bytes(buf.tobytes())


def _natural_key(name: str) -> list[object]:
    return [int(p) if p.isdigit() else p.lower() for p in re.split(r"(\d+)", name)]


def frame_times(
    names: Sequence[str], sensor: SensorConfig, *, strict: bool = True
) -> tuple[list[str], list[float], list[datetime | None]]:
    """Order frame names and give each its time in seconds from the first.

    If every name is sensor style, frames are ordered by timestamp and t comes from it; if
    none is, names are sorted naturally and spaced at the sensor's frame rate. A mix is an
    error (`FrameError` naming the odd files) with ``strict``: spacing every frame at the frame
    rate because of one stray file would silently remove the recording's real time gaps.
    With ``strict``, a name in the sensor's pattern with an impossible date
    (``[2025-13-45 ...].png``) and two frames with one timestamp (``[...].png`` and
    ``[...].PNG``) are errors too, naming the files. ``strict=False`` (ordering a batch only)
    sorts a mix naturally instead and allows both.
    """
    parsed = [_sensor_name_parts(n) for n in names]
    stamps = [None if p is None else p[0] for p in parsed]
    if strict:
        bad_dates = [(n, p[1]) for n, p in zip(names, parsed, strict=True) if p is not None and p[1] is not None]
        if bad_dates:
            bad_dates.sort(key=lambda p: _natural_key(p[0]))
            more = f" and {len(bad_dates) - 3} more" if len(bad_dates) > 3 else ""
            listed = ", ".join(f"{n} ({e})" for n, e in bad_dates[:3])
            raise FrameError(
                f"{len(bad_dates)} frame name(s) look like the sensor's "
                f"'[YYYY-MM-DD HH-MM-SS-mmm].png' but hold an invalid date or time: {listed}{more}; "
                "rename or remove them"
            )
    n_stamped = sum(s is not None for s in stamps)
    if strict and 0 < n_stamped < len(names):
        odd = sorted((n for n, s in zip(names, stamps, strict=True) if s is None), key=_natural_key)
        more = f" and {len(odd) - 5} more" if len(odd) > 5 else ""
        raise FrameError(
            f"{len(odd)} of {len(names)} frame names are not the sensor's "
            f"'[YYYY-MM-DD HH-MM-SS-mmm].png' while the others are: {', '.join(odd[:5])}{more}; "
            "remove or rename them, so that the real timestamps (and gaps) are used"
        )
    if names and n_stamped == len(names):
        pairs = sorted(zip(stamps, names, strict=True), key=lambda p: (p[0], p[1]))
        t0 = pairs[0][0]
        assert t0 is not None
        if strict:
            for (sa, na), (sb, nb) in zip(pairs, pairs[1:], strict=False):
                if sa == sb:
                    assert sa is not None
                    raise FrameError(
                        f"duplicate frame timestamp {sa.isoformat(sep=' ', timespec='milliseconds')}: "
                        f"{na} and {nb}; each frame needs its own time (remove or rename one)"
                    )
        ordered = [n for _, n in pairs]
        times = [((s - t0).total_seconds() if s is not None else 0.0) for s, _ in pairs]
        return ordered, times, [s for s, _ in pairs]
    ordered = sorted(names, key=_natural_key)
    dt = sensor.frame_interval
    return ordered, [i * dt for i in range(len(ordered))], [None] * len(ordered)


def is_macos_metadata(member: str) -> bool:
    """True for the files macOS adds beside real ones: zip members under ``__MACOSX/`` and
    AppleDouble files ``._NAME`` (resource forks, not images); sources skip them."""
    parts = member.replace("\\", "/").split("/")
    return "__MACOSX" in parts[:-1] or parts[-1].startswith("._")


class FrameSource:
    """Base of frame sources: iterable of `Frame` with a known length."""

    sensor: SensorConfig

    def __len__(self) -> int:
        raise NotImplementedError

    def __iter__(self) -> Iterator[Frame]:
        raise NotImplementedError

    def frames(self) -> list[Frame]:
        """All frames, decoded."""
        return list(self)


class FolderSource(FrameSource):
    """PNG files in a folder (not recursive)."""

    def __init__(self, folder: str | Path, sensor: SensorConfig, max_pixels: int = DEFAULT_MAX_PIXELS):
        self.folder = Path(folder)
        self.sensor = sensor
        self.max_pixels = max_pixels
        if not self.folder.is_dir():
            raise FrameError(f"{self.folder}: not a folder of PNG frames")
        names = [
            p.name
            for p in self.folder.iterdir()
            if p.is_file() and p.suffix.lower() == ".png" and not is_macos_metadata(p.name)
        ]
        if not names:
            raise FrameError(f"{self.folder}: no .png frames found")
        try:
            self.names, self.times, self.stamps = frame_times(names, sensor)
        except FrameError as exc:
            raise FrameError(f"{self.folder}: {exc}") from exc

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[Frame]:
        for i, (n, t, s) in enumerate(zip(self.names, self.times, self.stamps, strict=True)):
            path = self.folder / n
            try:
                data = path.read_bytes()
            except OSError as exc:
                raise FrameDecodeError(f"{path}: cannot read ({exc.strerror})") from exc
            img = decode_png(data, str(path), self.sensor, self.max_pixels)
            yield Frame(index=i, t=t, image=img, name=n, timestamp=s)


class ZipSource(FrameSource):
    """PNG members of a zip file (members in sub-folders are allowed; names are their base names).

    macOS metadata (``__MACOSX/`` and ``._*`` AppleDouble members, see `is_macos_metadata`) is
    skipped. An encrypted member is refused when the zip is opened; a member that cannot be
    extracted (bad CRC, corrupt data, unsupported compression) raises `FrameDecodeError`
    naming ``ZIP:MEMBER`` when it is read.
    """

    def __init__(self, path: str | Path, sensor: SensorConfig, max_pixels: int = DEFAULT_MAX_PIXELS):
        self.path = Path(path)
        self.sensor = sensor
        self.max_pixels = max_pixels
        with self._open() as zf:
            members = [
                m
                for m in zf.infolist()
                if not m.is_dir()
                and m.filename.lower().endswith(".png")
                and not is_macos_metadata(m.filename)
            ]
        encrypted = [m.filename for m in members if m.flag_bits & 0x1]
        if encrypted:
            raise FrameError(
                f"{self.path}:{encrypted[0]}: member is encrypted ({len(encrypted)} of "
                f"{len(members)} frames are); password-protected zips are not supported, "
                "extract the frames and open the folder instead"
            )
        if not members:
            raise FrameError(f"{self.path}: zip holds no .png frames")
        by_name: dict[str, str] = {}
        for m in members:
            base = Path(m.filename).name
            if base in by_name:
                raise FrameError(
                    f"{self.path}: two frames named {base} ({by_name[base]} and {m.filename}); "
                    "frames are identified by their file names, so each must be unique"
                )
            by_name[base] = m.filename
        try:
            self.names, self.times, self.stamps = frame_times(list(by_name), sensor)
        except FrameError as exc:
            raise FrameError(f"{self.path}: {exc}") from exc
        self._members = [by_name[n] for n in self.names]

    def __len__(self) -> int:
        return len(self.names)

    def _open(self) -> zipfile.ZipFile:
        try:
            return zipfile.ZipFile(self.path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise FrameError(f"{self.path}: not a readable zip file ({exc})") from exc

    def __iter__(self) -> Iterator[Frame]:
        with self._open() as zf:
            for i, member in enumerate(self._members):
                label = f"{self.path}:{member}"
                try:
                    data = zf.read(member)
                except (zipfile.BadZipFile, zlib.error, EOFError, OSError) as exc:
                    raise FrameDecodeError(f"{label}: damaged zip member, cannot extract it ({exc})") from exc
                except NotImplementedError as exc:
                    raise FrameDecodeError(f"{label}: cannot extract ({exc}); re-zip it with deflate") from exc
                except RuntimeError as exc:  # zipfile: encrypted member, password required
                    raise FrameDecodeError(f"{label}: cannot extract ({exc})") from exc
                img = decode_png(data, label, self.sensor, self.max_pixels)
                yield Frame(index=i, t=self.times[i], image=img, name=self.names[i], timestamp=self.stamps[i])


class ArraySource(FrameSource):
    """In-memory frames (tests, or a recording held in memory): arrays of shape (H, W) uint8
    (16-bit, (H, W, 1), and colour (H, W, 3) / (H, W, 4) arrays in OpenCV's BGR / BGRA channel
    order are converted to 8-bit gray with a `FrameConversionWarning`), with optional times in
    seconds (finite, strictly increasing; default: spaced at the sensor's frame rate from 0).
    Shapes, dtypes, channels and times are checked here, before the first frame is used. The
    images are held in a list; for a live stream, build each `Frame` as it arrives and give it
    to `pipeline.runner.Pipeline.process`."""

    def __init__(
        self,
        images: Iterable[NDArray[np.generic]],
        sensor: SensorConfig,
        times: Sequence[float] | None = None,
    ):
        self.sensor = sensor
        self.images = [np.asarray(im) for im in images]
        for i, im in enumerate(self.images):
            name = f"array[{i}]"
            if im.ndim not in (2, 3) or (im.ndim == 3 and im.shape[2] not in (1, 3, 4)):
                raise FrameTypeError(
                    f"{name}: image has shape {im.shape}, expected (H, W) gray, (H, W, 1), or "
                    "(H, W, 3 | 4) BGR / BGRA colour"
                )
            if im.shape[:2] != (sensor.height, sensor.width):
                raise FrameSizeError(
                    f"{name}: image is {im.shape[1]} x {im.shape[0]} px, "
                    f"expected {sensor.width} x {sensor.height} px"
                )
            if im.dtype not in (np.uint8, np.uint16):
                hint = " (scale a [0, 1] float image by 255 and cast to uint8)" if im.dtype.kind == "f" else ""
                raise FrameTypeError(f"{name}: image dtype {im.dtype}, expected uint8 (or uint16){hint}")
        if times is None:
            self.times = [i * sensor.frame_interval for i in range(len(self.images))]
        else:
            if len(times) != len(self.images):
                raise FrameError(f"times: {len(times)} values for {len(self.images)} images")
            self.times = []
            for i, t in enumerate(times):
                try:
                    value = float(t)
                except (TypeError, ValueError):
                    raise FrameTimeError(f"times[{i}]: {t!r} is not a number of seconds") from None
                check_frame_time(value, f"times[{i}]", self.times[-1] if self.times else None)
                self.times.append(value)

    def __len__(self) -> int:
        return len(self.images)

    def __iter__(self) -> Iterator[Frame]:
        for i, (im, t) in enumerate(zip(self.images, self.times, strict=True)):
            name = f"array[{i}]"
            yield Frame(index=i, t=t, image=to_gray_u8(im, name), name=name)


def session_sensor(path: str | Path) -> SensorConfig | None:
    """The sensor config stored in a session folder's ``session.json``, if there is one.

    Raises `ConfigFileError` (a ValueError) naming ``DIR/session.json`` and the field when the
    file is not JSON, not UTF-8, or its ``sensor`` entry is not a valid sensor config.
    """
    p = Path(path)
    meta = p / "session.json" if p.is_dir() else None
    if meta is None or not meta.is_file():
        return None
    data = load_mapping(meta, kind="JSON")
    sensor = data.get("sensor")
    if sensor is None:
        return None
    if not isinstance(sensor, dict):
        raise ConfigFileError(
            f"{meta}: sensor: expected a mapping of sensor settings, got {type(sensor).__name__}"
        )
    return validate_mapping(SensorConfig, sensor, meta, prefix="sensor")


def open_session(path: str | Path, sensor: SensorConfig | None = None) -> FrameSource:
    """Open SESSION: a folder of frames, a folder holding ``frames/``, or a zip of PNGs.

    The sensor config is, in order: the one given, the session's ``session.json``, the default.
    """
    p = Path(path)
    if not p.exists():
        raise FrameError(f"{p}: no such session (expected a folder of PNGs, a folder with frames/, or a zip)")
    cfg = sensor or session_sensor(p) or SensorConfig()
    if p.is_file():
        if zipfile.is_zipfile(p):
            return ZipSource(p, cfg)
        raise FrameError(f"{p}: not a zip file; expected a folder of PNGs or a zip")
    if (p / "frames").is_dir():
        return FolderSource(p / "frames", cfg)
    return FolderSource(p, cfg)
