"""Jacquard reader at its edges (issue 15, mutation testing of ``data/jacquard.py``): the
grasp-centre check's exact bounds, the threshold of the mask, the dtypes the reader returns,
what ``scan`` skips, and messages that name the file and the sizes."""

import cv2
import numpy as np
import pytest

from data_fixtures import write_dataset
from hybgrax.data import jacquard as jq


def _grasps(root, lines):
    jq.sample_path(root, "obj000", 0, "grasps.txt").write_text("".join(f"{s}\n" for s in lines))


@pytest.mark.parametrize("x,y,inside", [
    (-0.5, 10, True), (-0.51, 10, False), (31.5, 10, True), (31.51, 10, False),
    (10, -0.5, True), (10, -0.51, False), (10, 31.5, True), (10, 31.51, False),
    (0.4, 31.0, True)])
def test_a_grasp_centre_may_lie_anywhere_on_the_image_pixels_not_beyond(tmp_path, x, y, inside):
    """A 32×32 image covers [−0.5, 31.5] in pixel coordinates (pixel centres at integers):
    a centre on that square's edge is on the image, any further out is refused, naming the
    file, the grasp's line number and the image size."""
    write_dataset(tmp_path, 1, 1, size=32)
    _grasps(tmp_path, ["10;10;0;8;4", f"{x};{y};0;8;4"])
    if inside:
        s = jq.read_sample(tmp_path, ("obj000", 0))
        assert len(s.grasps) == 2 and s.grasps.x[1] == x and s.grasps.y[1] == y
    else:
        with pytest.raises(jq.DatasetFormatError,
                           match=rf"0_obj000_grasps\.txt: grasp 2 has its centre "
                                 rf"\({x:g}, {y:g}\) outside the 32×32 px image"):
            jq.read_sample(tmp_path, ("obj000", 0))


def test_a_sample_is_what_it_was_asked_for(tmp_path):
    write_dataset(tmp_path, 2, 2, size=32)
    s = jq.read_sample(tmp_path, ("obj001", 1), parts=("mask",))
    assert (s.object_id, s.index) == ("obj001", 1)
    assert s.rgb is None and s.mask.shape == (32, 32)
    with pytest.raises(ValueError, match=r"unknown sample parts \['depth', 'rgbd'\]"):
        jq.read_sample(tmp_path, ("obj001", 1), parts=("rgbd", "depth", "mask"))


def test_images_of_different_sizes_name_the_file_and_both_sizes(tmp_path):
    write_dataset(tmp_path, 1, 1, size=32)
    cv2.imwrite(str(jq.sample_path(tmp_path, "obj000", 0, "mask.png")),
                np.zeros((24, 40), np.uint8))  # 40 wide, 24 tall
    with pytest.raises(jq.DatasetFormatError,
                       match=r"0_obj000_mask\.png: mask is 40×24 px but RGB\.png is 32×32"):
        jq.read_sample(tmp_path, ("obj000", 0))
    cv2.imwrite(str(jq.sample_path(tmp_path, "obj000", 0, "RGB.png")),
                np.zeros((32, 48, 3), np.uint8))  # the first image not square: width × height
    with pytest.raises(jq.DatasetFormatError, match=r"0_obj000_perfect_depth\.tiff: "
                                                    r"perfect_depth is 32×32 px but RGB\.png "
                                                    r"is 48×32$"):
        jq.read_sample(tmp_path, ("obj000", 0))


def test_no_grasps_and_no_images_is_an_empty_sample_not_an_error(tmp_path):
    """An empty grasps file: no rectangle; with no image asked for, the centre check has
    nothing to check against (it must not index an empty array)."""
    write_dataset(tmp_path, 1, 1, size=32)
    _grasps(tmp_path, [])
    s = jq.read_sample(tmp_path, ("obj000", 0), parts=())
    assert len(s.grasps) == 0 and s.grasps.as_array().shape == (0, 5)
    _grasps(tmp_path, ["100;100;0;8;4"])  # off any image, but no image was read
    assert len(jq.read_sample(tmp_path, ("obj000", 0), parts=()).grasps) == 1


def test_grasps_file_numbers_types_and_bounds(tmp_path):
    """Rows come back as float64 (N,) arrays with θ negated into radians; openings and jaws
    must be > 0 (a fraction of a pixel is allowed); the message quotes at most 80 characters
    of the line."""
    path = tmp_path / "0_a_grasps.txt"
    path.write_text("1;2;90;0.5;0.25\n3;4;-45;1;1\n")
    g = jq.read_grasps_file(path)
    for v in g:
        assert v.dtype == np.float64 and v.shape == (2,)
    np.testing.assert_allclose(g.theta, [-np.pi / 2, np.pi / 4])
    np.testing.assert_array_equal(g.opening, [0.5, 1.0])
    np.testing.assert_array_equal(g.jaw, [0.25, 1.0])
    assert g.as_array().dtype == np.float64 and g.as_array().shape == (2, 5)
    for bad in ("1;2;3;0;5", "1;2;3;4;0", "1;2;3;4;-1"):
        path.write_text(bad + "\n")
        with pytest.raises(jq.DatasetFormatError, match=r"opening and jaws size > 0"):
            jq.read_grasps_file(path)
    long = "1;2;3;4;" + "9" * 100
    path.write_text(long + ";\n")
    with pytest.raises(jq.DatasetFormatError) as e:
        jq.read_grasps_file(path)
    assert f"got {long[:80]!r}" in str(e.value)


def test_grasps_file_with_bytes_that_are_not_utf8_names_the_line(tmp_path):
    """Latin-1 bytes in a grasps line are decoded as replacement characters, so the line is
    reported as malformed with its number, not a UnicodeDecodeError; a UTF-8 file whatever
    the locale's encoding."""
    path = tmp_path / "0_a_grasps.txt"
    path.write_bytes(b"1;2;3;4;5\n1;2;\xe9;4;5\n")
    with pytest.raises(jq.DatasetFormatError, match=r"0_a_grasps\.txt:2: .*got '1;2;\ufffd;4;5'"):
        jq.read_grasps_file(path)
    path.write_bytes("1;2;3;4;5 \u00a0\n".encode())  # a UTF-8 no-break space: stripped
    assert len(jq.read_grasps_file(path)) == 1


def test_group_jaw_sizes_keys_to_a_thousandth():
    """Lines whose x, y, θ agree to 3 decimals are one grasp; 0.01 apart they are two."""
    g = jq.Grasps.from_array([[1.0, 2.0, 0.5, 10, 1], [1.0004, 2.0, 0.5, 10, 2],
                              [1.01, 2.0, 0.5, 10, 3]])
    first, groups = jq.group_jaw_sizes(g)
    assert [list(x) for x in groups] == [[0, 1], [2]]
    np.testing.assert_array_equal(first.jaw, [1.0, 3.0])


def test_grasps_containers():
    e = jq.Grasps.empty()
    assert len(e) == 0 and all(v.shape == (0,) and v.dtype == np.float64 for v in e)
    g = jq.Grasps.from_array(np.arange(10, dtype=np.int32).reshape(2, 5))
    assert len(g) == 2 and g.x.dtype == np.float64
    np.testing.assert_array_equal(g.opening, [3.0, 8.0])
    assert g.as_array().dtype == np.float64
    with pytest.raises(ValueError):
        jq.Grasps.from_array(np.zeros((2, 4)))


def test_mask_threshold_is_above_127(tmp_path):
    """Jacquard's masks are 0 / 255; the reader takes > 127 as object: 127 is not, 128 is."""
    path = tmp_path / "m.png"
    cv2.imwrite(str(path), np.array([[0, 126, 127, 128, 255]], np.uint8))
    np.testing.assert_array_equal(jq.read_jacquard_mask(path), [[False, False, False, True, True]])


def test_depth_reader_refusals_name_the_file(tmp_path):
    zeros = tmp_path / "0_a_perfect_depth.tiff"
    cv2.imwrite(str(zeros), np.zeros((8, 8), np.float32))  # all 0: no reading (> 0 needed)
    with pytest.raises(jq.DatasetFormatError, match=r"0_a_perfect_depth\.tiff: depth has no "
                                                    r"valid reading"):
        jq.read_tiff_depth(zeros)
    mm = tmp_path / "mm.tiff"
    cv2.imwrite(str(mm), np.full((8, 8), 700, np.uint16))
    with pytest.raises(jq.DatasetFormatError,
                       match=r"mm\.tiff: depth must be float metres, got uint16 \(.*multiply by "
                             r"0\.001 and save as float TIFF\)$"):
        jq.read_tiff_depth(mm)
    rgb = tmp_path / "c.tiff"
    cv2.imwrite(str(rgb), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(jq.DatasetFormatError, match=r"c\.tiff: depth must be single-channel, "
                                                    r"got shape \(8, 8, 3\)"):
        jq.read_tiff_depth(rgb)
    text = tmp_path / "t.tiff"
    text.write_text("not a tiff")
    with pytest.raises(jq.DatasetFormatError, match=r"t\.tiff: not a readable image"):
        jq.read_tiff_depth(text)
    ok = tmp_path / "ok.tiff"
    d = np.full((8, 8), 0.7, np.float32)
    d[0, 0] = -1.0  # stereo's invalid mark: kept as a hole
    cv2.imwrite(str(ok), d)
    got = jq.read_tiff_depth(ok)
    assert got.dtype == np.float32 and got[0, 0] == -1.0


def test_scan_skips_hidden_folders_loose_files_and_other_objects_files(tmp_path):
    write_dataset(tmp_path, 1, 1, size=32)
    (tmp_path / ".cache").mkdir()
    (tmp_path / ".cache" / "0_.cache_RGB.png").write_bytes(b"")
    (tmp_path / "0_loose_RGB.png").write_bytes(b"")  # a file at the root, not a folder
    (tmp_path / "obj000" / "5_other_RGB.png").write_bytes(b"")  # another object's name
    assert [r.key for r in jq.scan(tmp_path)] == ["obj000/0"]
    with pytest.raises(FileNotFoundError, match="nope"):
        jq.scan(tmp_path / "nope")


def test_camera_intrinsics_from_dicts_and_per_sample_files(tmp_path):
    cam = jq.Intrinsics.from_dict({"fx": 1, "fy": 2, "cx": 3, "cy": 4, "width": 5,
                                   "height": 6})  # no "extra": an empty dict
    assert cam.extra == {} and cam.fx == 1.0
    with pytest.raises(jq.DatasetFormatError, match=r"^camera: bad camera intrinsics"):
        jq.Intrinsics.from_dict({"fx": 1})
    write_dataset(tmp_path, 1, 1, size=32, camera=False)
    jq.sample_path(tmp_path, "obj000", 0, "camera.json").write_text(
        '{"fx": 9, "fy": 9, "cx": 1, "cy": 1, "width": 32, "height": 32}')
    assert jq.read_camera(tmp_path, "obj000", 0).fx == 9.0
    assert jq.read_camera(tmp_path, "obj000") is None  # without an index: the root's only
    assert jq.read_camera(tmp_path, None, 0) is None
    (tmp_path / "camera.json").write_text("{not json")
    with pytest.raises(jq.DatasetFormatError, match=r"camera\.json: invalid JSON"):
        jq.read_camera(tmp_path)
