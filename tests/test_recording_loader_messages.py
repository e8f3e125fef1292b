"""Recording loader: a CSV with a UTF-8 byte-order mark, and the messages for malformed CSV
rows and for .npz files that are not archives or hold object arrays."""

import numpy as np
import pytest

from mfal.recordings import Recording, load_recording, save_recording

RATE = 500.0
HEAD = "# sample_rate=500\n# kind=babbling\n# subject=s01\ntime,angle,u1,u2\n"  # 4 lines


def _rows(n=8):
    return [f"{i / RATE!r},{0.01 * i!r},0.5,0.25" for i in range(n)]


def _csv(path, rows, newline="\n"):
    path.write_bytes((HEAD + "\n".join(rows) + "\n").replace("\n", newline).encode())
    return path


def _error(path):
    with pytest.raises(ValueError) as info:
        load_recording(path)
    return str(info.value)


def _same(a, b):
    for name in ("time", "angle", "emg"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert (a.channels, a.sample_rate, a.kind, a.start_label, a.metadata) == \
        (b.channels, b.sample_rate, b.kind, b.start_label, b.metadata)


def test_a_byte_order_mark_is_ignored(tmp_path):
    t = np.arange(40) / RATE
    rec = Recording(t, 0.3 * np.sin(t), np.column_stack([0.5 + t, 0.2 + 0 * t]), ("u1", "u2"),
                    RATE, "demonstration", "-20", metadata={"subject": "s01"})
    plain = save_recording(rec, tmp_path / "plain.csv")
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + plain.read_bytes())
    _same(load_recording(plain), load_recording(bom))
    assert load_recording(bom).metadata == {"subject": "s01"}


def test_an_excel_style_file_with_a_mark_and_crlf_reads(tmp_path):
    plain = load_recording(_csv(tmp_path / "plain.csv", _rows()))
    excel = tmp_path / "excel.csv"
    excel.write_bytes(b"\xef\xbb\xbf" + _csv(tmp_path / "x.csv", _rows(), "\r\n").read_bytes())
    _same(plain, load_recording(excel))


@pytest.mark.parametrize("row, what", [
    ("0.006,0.06,0.5", "line 7: 3 values, the header has 4 columns"),
    ("0.006,0.06,0.5,0.25,1", "line 7: 5 values, the header has 4 columns"),
    ("0.006,abc,0.5,0.25", "line 7: 'abc' is not a number"),
    ("0.006,0.06,0.5,1_0", "line 7: '1_0' is not a number"),  # numpy's parser decides
    ("0.006,0.06,,0.25", "line 7: an empty value"),
])
def test_a_malformed_row_is_named_by_its_file_line(tmp_path, row, what):
    rows = _rows()
    rows[2] = row  # data starts at line 5
    message = _error(_csv(tmp_path / "bad.csv", rows))
    assert f"bad.csv: data: unreadable row at {what}" in message
    assert "usecols" not in message


def test_line_numbers_count_blank_lines_and_rows_that_all_differ(tmp_path):
    rows = _rows()
    rows[3:3] = ["", ""]  # skipped by the reader, still lines of the file
    rows[6] = rows[6] + ",9"
    assert "gap.csv: data: unreadable row at line 11: 5 values, the header has 4 columns" in \
        _error(_csv(tmp_path / "gap.csv", rows))
    short = [r.rsplit(",", 1)[0] for r in _rows()]  # every row one value short
    message = _error(_csv(tmp_path / "short.csv", short))
    assert "short.csv: data: unreadable row at line 5: 3 values, the header has 4 columns" in \
        message


@pytest.mark.parametrize("content, extra", [
    (b"time,angle\n0,0\n", ""),
    (b"", " (the file is empty)"),
    (b"PK\x03\x04junk", ""),
])
def test_an_npz_that_is_not_a_zip_archive(tmp_path, content, extra):
    (tmp_path / "x.npz").write_bytes(content)
    message = _error(tmp_path / "x.npz")
    assert message.endswith("x.npz: not a readable .npz recording: not a valid .npz (zip) "
                            f"archive{extra}")
    assert "pickle" not in message


def test_an_npy_renamed_npz_is_not_read_as_an_array(tmp_path):
    np.save(tmp_path / "a.npy", np.zeros((3, 3)))
    (tmp_path / "a.npy").rename(tmp_path / "a.npz")
    assert "a.npz: not a readable .npz recording: not a valid .npz (zip) archive" in \
        _error(tmp_path / "a.npz")


class _Trap:
    """Unpickling it would create ``path``: the test that nothing is unpickled."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return open, (self.path, "w")


def _npz(path, **arrays):
    t = np.arange(10) / RATE
    base = {"time": t, "angle": 0 * t, "emg": np.ones((10, 1)), "channels": np.array(["u1"]),
            "sample_rate": np.array("500"), "kind": np.array("babbling")}
    np.savez(path, **{**base, **arrays})
    return path


@pytest.mark.parametrize("name", ["channels", "subject"])
def test_object_arrays_are_refused_never_unpickled(tmp_path, name):
    sentinel = tmp_path / "unpickled"
    path = _npz(tmp_path / "obj.npz", **{name: np.array([_Trap(sentinel)], dtype=object)})
    message = _error(path)
    assert f"obj.npz: {name}: not a readable .npz array (an object array, refused" in message
    assert not sentinel.exists()


def test_a_corrupt_member_names_the_array(tmp_path):
    path = _npz(tmp_path / "c.npz")
    data = bytearray(path.read_bytes())
    at = data.find((np.arange(10) / RATE).tobytes())  # np.savez stores, does not compress
    data[at + 20] ^= 0xFF
    path.write_bytes(bytes(data))
    assert "c.npz: time: not a readable .npz array (Bad CRC-32" in _error(path)


def test_a_csv_that_is_not_utf8_is_named_with_the_remedy(tmp_path):
    path = tmp_path / "cp1252.csv"  # a spreadsheet's "°" in the metadata, in cp1252
    path.write_bytes(("# sample_rate=500\n# kind=babbling\n# note=30°\ntime,angle,u1\n"
                      "0,0,0.5\n0.002,0,0.5\n").encode("cp1252"))
    message = _error(path)
    assert "cp1252.csv: not UTF-8 text (byte 43: invalid start byte); save the CSV as UTF-8" \
        in message


def test_a_reviewers_argument_mistakes_are_named(tmp_path):
    """A channel given as a string was split into letters, a rate given as text failed in
    numpy, a NaN target passed, and a boolean angle array loaded as data."""
    from mfal.recordings import load_recordings
    from mfal.preprocessing import preprocess_trial

    t = np.arange(200) / RATE
    rec = Recording(t, 0.3 * np.sin(t), np.column_stack([0.5 + t, 0.2 + 0 * t]), ("u1", "u2"),
                    RATE, "demonstration", "-20")
    path = save_recording(rec, tmp_path / "demo.csv")
    with pytest.raises(ValueError, match=r"^channels: expected a list of channel names, got the "
                                         r"string 'u1' \(give \['u1'\]\)"):
        load_recording(path, channels="u1")
    with pytest.raises(ValueError, match=r"channels: expected channel names \(strings\)"):
        rec.select([1])
    assert load_recording(path, channels=["u2"]).channels == ("u2",)
    with pytest.raises(ValueError, match=r"^expected_rate: must be a number \[Hz\], got '500'"):
        load_recordings([path], expected_rate="500")
    with pytest.raises(ValueError, match=r"^min_duration: must be a number \[s\], got True"):
        load_recordings([path], min_duration=True)
    with pytest.raises(ValueError, match=r"^target: must be a finite angle \[rad\] or None, "
                                         r"got nan"):
        preprocess_trial(rec, ["u1"], 0.02, 0.2, target=float("nan"))
    arrays = dict(np.load(save_recording(rec, tmp_path / "demo.npz"), allow_pickle=False))
    np.savez(tmp_path / "bool.npz", **{**arrays, "angle": arrays["angle"] > 0})
    with pytest.raises(ValueError, match=r"bool.npz: angle: expected real numbers, got dtype "
                                         r"bool"):
        load_recording(tmp_path / "bool.npz")
