"""make demo runs again over its own previous output: each story's commands replace the files the
previous demo wrote (a second run used to stop at fit-vibration's existing frequencies.csv)."""

from longreach.demo import Story, calibration_story


def test_the_calibration_story_runs_twice_in_the_same_folder(tmp_path):
    for _ in range(2):
        s = Story(tmp_path, live=False)
        calibration_story(s)  # a step that fails raises SystemExit naming it
        assert s.sections and all(lines for _, lines in s.sections)
    assert (tmp_path / "calibration" / "base.toml").is_file()
