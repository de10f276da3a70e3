import pytest

from ovrecon.errors import ConfigError, MissingFileError, SceneNotFoundError, UnsafePathError
from ovrecon.scale.scenes import parse_scene_list, select_scenes

AVAILABLE = ["scene-0061", "scene-0103", "scene-0553", "scene-0655", "scene-0001"]


def test_all_list_and_file(tmp_path):
    assert select_scenes(AVAILABLE, "all") == AVAILABLE
    assert select_scenes(AVAILABLE, "scene-0553, scene-0061,scene-0553") == ["scene-0553", "scene-0061"]
    listing = tmp_path / "scenes.txt"
    listing.write_text("# val\nscene-0103\n\n  scene-0001   # last\n")
    assert select_scenes(AVAILABLE, f"@{listing}") == ["scene-0103", "scene-0001"]


def test_bad_lists_name_the_problem(tmp_path):
    with pytest.raises(SceneNotFoundError, match=r"^root: no scene scene-9, scene-8$"):
        select_scenes(AVAILABLE, "scene-9,scene-0061,scene-8", dataroot="root")
    with pytest.raises(MissingFileError, match=r"nope.txt: no such scene list file \(--scenes @FILE\)"):
        parse_scene_list(f"@{tmp_path / 'nope.txt'}")
    (tmp_path / "empty.txt").write_text("# nothing\n\n")
    with pytest.raises(ConfigError, match="empty.txt: the scene list names no scene"):
        parse_scene_list(f"@{tmp_path / 'empty.txt'}")
    with pytest.raises(ConfigError, match="--scenes: empty"):
        parse_scene_list("  ")
    with pytest.raises(ConfigError, match="names no scene"):
        parse_scene_list(",,")
    with pytest.raises(UnsafePathError, match=r"scene name '\.\./x'"):
        select_scenes(["../x"], "all")


def test_official_split_keeps_its_scenes():
    pytest.importorskip("nuscenes.utils.splits", reason="the split lists are the nuScenes devkit's")
    # scene-0061, -0553, -0655, -0757 ... are mini_train; scene-0103 and -0916 mini_val; scene-0001 is in neither
    assert select_scenes(AVAILABLE, "all", split="mini_val") == ["scene-0103"]
    assert select_scenes(AVAILABLE, "all", split="mini_train") == ["scene-0061", "scene-0553", "scene-0655"]
    with pytest.raises(SceneNotFoundError, match="none of the selected scenes is in split 'mini_val'"):
        select_scenes(AVAILABLE, "scene-0061", split="mini_val")
    with pytest.raises(ConfigError, match=r"--split 'trian': unknown split \(known: .*mini_train"):
        select_scenes(AVAILABLE, "all", split="trian")


def test_a_scene_list_file_is_not_echoed(tmp_path):
    """--scenes @/etc/passwd: the error says the file and how many names were unknown, three clipped."""
    from ovrecon.scale.scenes import select_scenes

    listing = tmp_path / "secrets.txt"
    listing.write_text("".join(f"line-{i}-SECRET-{'y' * 40}\n" for i in range(40)) + "scene-1\n")
    with pytest.raises(SceneNotFoundError) as info:
        select_scenes(["scene-1"], f"@{listing}", dataroot="root")
    message = str(info.value)
    assert message.startswith(f"root: 40 of the 41 name(s) in {listing} are no scene of the dataset (first: 'line-0-SE...'")
    assert "SECRET" not in message and message.count("line-") == 3 and "yyyy" not in message
