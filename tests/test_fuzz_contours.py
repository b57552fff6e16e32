"""Property-based fuzzing of the contour readers (CSV, .npy, SVG) and their validation, issue 13.

Files built from valid contours and then damaged (junk lines, NaN and infinite coordinates, ragged
rows, binary bytes, truncated or bit-flipped ``.npy`` files, random SVG path data, broken XML, entity
expansion) must be read and validated, or refused with a :class:`~formationkit.errors.FormationError`,
never another exception.  ``FORMATIONKIT_FUZZ_EXAMPLES`` scales the run, as in ``test_fuzz_scenarios``.
"""

from __future__ import annotations

import io
import os
import tempfile
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, example, given, settings
from hypothesis import strategies as st

from formationkit.errors import FormationError
from formationkit.io.contour import read_contour, resample_closed, validate_contour
from test_fuzz_scenarios import LOG, run_case

EXAMPLES = int(os.environ.get("FORMATIONKIT_FUZZ_EXAMPLES", "40"))
SETTINGS = settings(
    max_examples=EXAMPLES,
    deadline=timedelta(seconds=30),
    derandomize="FORMATIONKIT_FUZZ_EXAMPLES" not in os.environ,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    phases=[Phase.explicit, Phase.reuse, Phase.generate] if LOG else list(Phase),
)


def read_and_validate(name: str, content: bytes, samples: int = 64, harmonics: int = 3) -> None:
    """What ``formationkit shape fit`` does with a file before fitting; a project error is a fine answer."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_bytes(content)
        try:
            P = read_contour(path, samples=samples)
            Q = validate_contour(P, source=str(path), n_harmonics=harmonics)
            R = resample_closed(Q, 32)
        except FormationError as exc:
            assert str(exc).strip()
            return
        assert Q.ndim == 2 and Q.shape[1] in (2, 3) and np.isfinite(Q).all()
        assert R.shape == (32, Q.shape[1]) and np.isfinite(R).all()


# ---------------------------------------------------------------------------- CSV
_circle = np.stack(
    [np.cos(np.linspace(0, 2 * np.pi, 24, endpoint=False)), np.sin(np.linspace(0, 2 * np.pi, 24, endpoint=False))],
    axis=1,
)
VALID_LINES = [f"{x:.6f},{y:.6f}" for x, y in _circle]
JUNK_LINES = [
    "x,y",
    "nan,0",
    "inf,1",
    "-inf,-inf",
    "1e999,2",
    "1,2,3",
    "1,2,3,4",
    "1",
    "",
    ",,,",
    "# comment",
    "a,b",
    "1;2",
    "1 2",
    "0x10,1",
    "1_000,2",
    "\x00,1",
    "1,\x00",
    "é,ü",
    "1,2\r",
    '"1","2"',
    '"1,2',
    "1e-400,0",
    "5e-324,5e-324",
    "1e308,1e308",
    "-0,-0",
    "NaN,NaN",
    "infinity,1",
    "1,2,",
    "  3 , 4  ",
]

csv_lines = st.lists(
    st.one_of(
        st.sampled_from(VALID_LINES),
        st.sampled_from(JUNK_LINES),
        st.tuples(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True)).map(
            lambda p: f"{p[0]!r},{p[1]!r}"
        ),
    ),
    min_size=0,
    max_size=60,
)


@SETTINGS
@given(
    lines=csv_lines, binary=st.binary(max_size=64), where=st.integers(0, 3), suffix=st.sampled_from([".csv", ".txt"])
)
@example(lines=VALID_LINES, binary=b"\xff\xfe\x00", where=1, suffix=".csv")  # invalid UTF-8 (was a traceback)
@example(lines=VALID_LINES[:5] + ["1,\x00"], binary=b"", where=0, suffix=".csv")  # NUL byte (csv.Error)
@example(lines=VALID_LINES[:3], binary=b"", where=0, suffix=".csv")  # too few points
def test_fuzzed_csv_contours_read_or_refuse(lines, binary, where, suffix):
    text = "\n".join(lines).encode("utf-8", "surrogatepass")
    content = {0: text, 1: binary + text, 2: text + binary, 3: text[: len(text) // 2] + binary}[where]
    run_case(read_and_validate, "contour" + suffix, content)


# ---------------------------------------------------------------------------- .npy
def _npy(array) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=True)
    return buf.getvalue()


npy_arrays = st.sampled_from(
    [
        _circle,
        _circle.astype(np.float32),
        _circle[:, :1],
        np.zeros((0, 2)),
        np.zeros(5),
        np.zeros((3, 3, 3)),
        _circle.astype(complex),
        _circle.astype(np.int64),
        np.array(["a", "b"]),
        np.array([[np.nan, 1.0]] * 9),
        np.array([1, None], dtype=object),
        np.zeros(4, dtype=[("x", float), ("y", float)]),
        np.full((9, 2), np.inf),
        np.array(True),
        np.concatenate([_circle, np.zeros((24, 1))], axis=1),
    ]
)


@SETTINGS
@given(
    array=npy_arrays,
    cut=st.integers(0, 200),
    flips=st.lists(st.tuples(st.integers(0, 400), st.integers(0, 255)), max_size=4),
)
@example(array=np.array([1, None], dtype=object), cut=0, flips=[])  # pickled object array (allow_pickle=False)
@example(array=_circle.astype(complex), cut=0, flips=[])  # complex coordinates
@example(array=_circle, cut=150, flips=[])  # truncated data
@example(array=np.zeros((0, 2)), cut=0, flips=[])  # no points (was an IndexError)
@example(array=_circle, cut=0, flips=[(60, 0xC3)])  # damaged header (tokenize.TokenError)
def test_fuzzed_npy_contours_read_or_refuse(array, cut, flips):
    data = bytearray(_npy(array))
    for position, byte in flips:
        if position < len(data):
            data[position] = byte
    if cut:
        data = data[: max(0, len(data) - cut)]
    run_case(read_and_validate, "contour.npy", bytes(data))


# ---------------------------------------------------------------------------- SVG
NUMBERS = st.one_of(
    st.integers(-1000, 1000).map(str),
    st.sampled_from(["0", "1e308", "-1e308", "1e-320", "nan", "inf", "1e400", ".", "-", "1.2.3", "1e"]),
    st.floats(-1e6, 1e6, allow_nan=False).map(lambda v: f"{v:.6g}"),
)
COMMANDS = st.sampled_from(list("MmLlHhVvCcSsQqTtAaZz"))
path_data = st.lists(st.one_of(COMMANDS, NUMBERS, st.just(","), st.just(" ")), max_size=60).map(" ".join)

SVG = '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100"><path d="{d}"/></svg>'
VALID_D = "M 10 10 L 90 10 Q 95 50 90 90 C 60 95 40 95 10 90 A 5 5 0 0 1 10 10 Z"
BROKEN_SVG = [
    b"",
    b"<svg",
    b"<svg></svg>",
    b"not xml at all",
    b"<?xml version='1.0'?><svg><path d='M 0 0 Z'/></svg>",
    b"<svg><path/></svg>",
    b"<svg><path d=''/></svg>",
    b"<svg><rect x='0' y='0' width='1' height='1'/></svg>",
    b"<svg><path d='M 0 0 L 0 0 L 0 0 Z'/></svg>",
    b"<svg><path d='M 0 0 A 0 0 0 0 1 0 0 Z'/></svg>",
    (
        b'<?xml version="1.0"?><!DOCTYPE lolz [<!ENTITY lol "lol"><!ENTITY lol2 "&lol;&lol;&lol;&lol;&lol;&lol;'
        b'&lol;&lol;&lol;&lol;"><!ENTITY lol3 "&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;&lol2;">'
        b'<!ENTITY lol4 "&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;&lol3;">]>'
        b'<svg><path d="&lol4;"/></svg>'
    ),
    b"\xff\xfe<\x00s\x00v\x00g\x00",
    "<svg><path d='M 0 0 L 1 0 L 1 1 Z' é/></svg>".encode(),
]


@SETTINGS
@given(
    d=st.one_of(path_data, st.just(VALID_D), path_data.map(lambda d: VALID_D + " " + d)),
    broken=st.sampled_from([None] + BROKEN_SVG),
    samples=st.sampled_from([3, 8, 64, 400]),
)
@example(d=VALID_D, broken=None, samples=64)
@example(d="M 0 0 L 1e308 0 L 1e308 1e308 Z", broken=None, samples=64)  # overflowing lengths
@example(d="M 0 0 L nan 0 L 1 1 Z", broken=None, samples=64)
@example(d="M 0 0 A 0 0 0 0 1 0 0 Z", broken=None, samples=64)  # degenerate arc
def test_fuzzed_svg_contours_read_or_refuse(d, broken, samples):
    content = broken if broken is not None else SVG.format(d=d).encode()
    run_case(read_and_validate, "contour.svg", content, samples)


def test_unknown_suffix_and_directory_are_refused(tmp_path):
    with pytest.raises(FormationError, match="unknown contour format"):
        read_and_validate_raising(tmp_path / "c.json", b"[]")
    (tmp_path / "d.csv").mkdir()
    with pytest.raises(FormationError, match="d.csv"):
        read_contour(tmp_path / "d.csv")


def read_and_validate_raising(path: Path, content: bytes):
    path.write_bytes(content)
    return validate_contour(read_contour(path), source=str(path))
