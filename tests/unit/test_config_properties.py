"""Property: any edit of one value in the shipped config either loads or raises a ConfigError
that names the file, the key and the value; never any other exception (Hypothesis)."""

from __future__ import annotations

import math
import re
import tempfile
from pathlib import Path

from hypothesis import given
from hypothesis import strategies as st

from ni_mav.config import default_config_path, load_config
from ni_mav.errors import ConfigError

SOURCE = default_config_path()
TEXT = SOURCE.read_text()
#: Every ``key = value`` line of the shipped config, with its [table].
_ASSIGNMENT = re.compile(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*)(\s*=\s*)(.*?)(\s*#.*)?$")
LINES = TEXT.splitlines()
KEY_LINES = [k for k, line in enumerate(LINES)
             if _ASSIGNMENT.match(line) and not line.lstrip().startswith("#")]


def _toml_float(x: float) -> str:
    if math.isnan(x):
        return "nan"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    return repr(x)


_scalars = st.one_of(
    st.integers(min_value=-10**6, max_value=10**6).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(_toml_float),
    st.booleans().map(lambda b: "true" if b else "false"),
    st.text(alphabet="abcdefghijklmnopqrstuvwxyz_:/.0123456789 ", max_size=20).map(
        lambda s: '"' + s + '"'),
)
VALUES = st.one_of(_scalars, st.lists(_scalars, max_size=4).map(lambda xs: "[" + ", ".join(xs) + "]"),
                   st.just("{}"), st.just("[[1, 2], [3]]"))


def _edited(line_index: int, value: str) -> str:
    lines = list(LINES)
    match = _ASSIGNMENT.match(lines[line_index])
    lines[line_index] = f"{match.group(1)}{match.group(2)}{match.group(3)}{value}"
    return "\n".join(lines) + "\n"


@given(line=st.sampled_from(KEY_LINES), value=VALUES)
def test_one_edited_value_loads_or_names_file_key_and_value(line, value):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "edited.toml"
        path.write_text(_edited(line, value))
        # The airframe file is relative to the config: keep the shipped one reachable.
        (Path(tmp) / "airframes").symlink_to(SOURCE.parent / "airframes")
        try:
            load_config(path, certify=False)
        except ConfigError as error:
            message = str(error)
            assert message.startswith(str(path)) or message.startswith(str(error.source))
            assert error.key and error.allowed
            assert " = " in message and "expected" in message


@given(text=st.text(max_size=200))
def test_any_text_loads_or_raises_a_config_error(text):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "random.toml"
        path.write_text(text)
        try:
            load_config(path, certify=False)
        except ConfigError as error:
            assert error.source == str(path)
