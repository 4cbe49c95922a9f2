"""Result files are written atomically: streamed into a temporary file beside the target and
renamed onto it, so a reader sees the old file or the new one, never part of either."""

import numpy as np
import pytest

from cornea_fenicsx.results.files import atomic_file, write_npz


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "solution.npz"
    write_npz(path, compress=False, displacement=np.arange(6.0).reshape(2, 3))
    with pytest.raises(RuntimeError, match="stopped"):
        with atomic_file(path) as fh:
            fh.write(b"half a file")
            raise RuntimeError("stopped")
    assert [p.name for p in tmp_path.iterdir()] == ["solution.npz"]
    np.testing.assert_array_equal(np.load(path)["displacement"], np.arange(6.0).reshape(2, 3))


@pytest.mark.parametrize("compress", [False, True])
def test_npz_streamed_to_its_file_reads_back_exactly(tmp_path, compress):
    # more than numpy's 16 MiB write buffer, non-contiguous too: the file is written in chunks
    displacement = np.random.default_rng(1).random((1, 800_000, 3))  # 19 MB
    index = np.arange(3 * 400_000, dtype=np.int64).reshape(-1, 3)[::2]
    write_npz(tmp_path / "s.npz", compress=compress, displacement=displacement, node_grid_index=index,
              solved_part=np.array("quarter"))
    data = np.load(tmp_path / "s.npz")
    np.testing.assert_array_equal(data["displacement"], displacement)
    np.testing.assert_array_equal(data["node_grid_index"], index)
    assert str(data["solved_part"]) == "quarter"
    assert [p.name for p in tmp_path.iterdir()] == ["s.npz"]
    import zipfile

    with zipfile.ZipFile(tmp_path / "s.npz") as archive:  # deflated only when asked
        assert {m.compress_type for m in archive.infolist()} == {zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED}
