"""Scene files: the default scene is valid; invalid files fail with an error naming the field."""

from __future__ import annotations

import re

import pytest

from common.scene import DEFAULT_SCENE, SceneError, grasp_ids, load_scene, parse_scene

TEXT = DEFAULT_SCENE.read_text()


def test_default_scene_has_four_lettered_objects_with_one_to_three_grasps():
    scene = load_scene()
    assert [o.id for o in scene.objects] == ["A", "B", "C", "D"]
    assert "houseplant" in [o.name for o in scene.objects]
    for obj in scene.objects:
        assert 1 <= len(obj.grasps) <= 3
        for g in obj.grasps:
            assert 2 <= len(g.keypoints) <= 3 and g.keypoints[-1].label == "grasp"
    assert grasp_ids(scene)[:2] == ["A/front", "A/top"]


def test_keypoints_lie_above_the_table():
    scene = load_scene()
    top = scene.table.pose.position[2]
    for obj in scene.objects:
        for g in obj.grasps:
            for kp in g.keypoints:
                assert kp.pose.position[2] > top


def _mutate(pattern: str, repl: str, count: int = 1) -> str:
    out, n = re.subn(pattern, repl, TEXT, count=count)
    assert n == count, pattern
    return out


@pytest.mark.parametrize(
    "text,field",
    [
        (_mutate(r"size = \[0\.6, 1\.2, 0\.04\]", 'size = [0.6, "wide", 0.04]'), r"\$\.table\.size\[1\]"),
        (_mutate(r'label = "approach"', 'label = "wave"'), r"\$\.objects\[0\]\.grasps\[0\]\.keypoints\[0\]\.label"),
        (_mutate(r'id = "B"', 'id = "A"'), r"\$\.objects\[1\]\.id"),
        (
            _mutate(r"start_pose = \[\[[^]]*\], \[[^]]*\]\]", "start_pose = [[0.55, 0.0, 1.0], [0.0, 0.0, 0.0, 2.0]]"),
            r"\$\.start_pose: orientation has norm",
        ),
        (_mutate(r"start_pose = \[\[[^]]*\]", "start_pose = [[55.0, 0.0, 1.0]"), r"\$\.start_pose: position"),
        (
            TEXT.replace('label = "grasp"', 'label = "pre-grasp"', 1),
            r"\$\.objects\[0\]\.grasps\[0\]\.keypoints\[2\]\.label",
        ),
        ("name = 'x'\n", r"missing required field `table`"),
    ],
)
def test_invalid_scene_names_the_field(text, field):
    with pytest.raises(SceneError, match=field):
        parse_scene(text)


def test_too_many_keypoints_names_the_count_and_range():
    block = '[[objects.grasps.keypoints]]\nlabel = "approach"\npose = [[0.5, 0.0, 0.9], [0.0, 0.0, 0.0, 1.0]]\n'
    header = "[[objects.grasps.keypoints]]\n"
    text = TEXT.replace(header, block + header, 1)
    with pytest.raises(SceneError, match=r"\$\.objects\[0\]\.grasps\[0\]\.keypoints: 4 keypoints, allowed 2-3"):
        parse_scene(text)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(SceneError, match="cannot read"):
        load_scene(tmp_path / "nope.toml")
