"""Issue 9 items 6 and 7 (frames): ``frames: 99999999999999999999`` or the same via ``--frames`` was
an OverflowError traceback; ``frames: 1-1000000`` took about 20 minutes to validate (the camera was
tested against the body at every frame). Frame numbers are now 32-bit, refused in one line
otherwise; a job's frames are held as runs (:class:`FrameSet`, O(ranges)) and the camera checks
are bounded, so a million frames validate in seconds and a camera inside the body between two
far keyframes is still caught.

Before the fix: every out-of-range case gave OverflowError (or ValueError for 5000 digits), the
unicode digits were read as frames, the 1-1000000 validation ran past its time limit, and
FrameSet did not exist.
"""

from __future__ import annotations

import time

import pytest

from farmcoat.errors import FarmcoatError
from farmcoat.frameranges import MAX_FRAME, MIN_FRAME, FrameSet, format_frames, parse_frames

from .helpers import assert_cli_bad, invoke, raises_one_line, write_job
from .limited import run_limited

HUGE = "99999999999999999999"


@pytest.mark.parametrize(
    "text", [HUGE, f"-{HUGE}", f"1-{HUGE}", f"1-10x{HUGE}", "9" * 5000, f"{2**31}", f"{-(2**31) - 1}-0", f"1,{HUGE}"]
)
def test_frame_numbers_beyond_32_bits_are_refused(text):
    raises_one_line(lambda: parse_frames(text), "out of range")


def test_the_32_bit_bounds_are_frames():
    assert parse_frames(f"{MAX_FRAME}") == [MAX_FRAME]
    assert parse_frames(f"{MIN_FRAME}-{MIN_FRAME + 2}") == [MIN_FRAME, MIN_FRAME + 1, MIN_FRAME + 2]


@pytest.mark.parametrize("text", ["١-٣", "１-３", "1-²"])
def test_only_ascii_digits(text):
    raises_one_line(lambda: parse_frames(text), "not a frame")


@pytest.mark.parametrize("frames", [HUGE, f"'1-{HUGE}'", "9" * 400, f"'1-48x{HUGE}'"])
@pytest.mark.parametrize("command", ["validate", "run"])
def test_huge_frames_in_a_job(tmp_path, frames, command):
    job = write_job(tmp_path / "job.yaml", frames=frames)
    code, out, err = invoke(command, job)
    assert_cli_bad(code, err, "job.yaml:2: frames", "out of range")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("command", ["validate", "run", "info"])
def test_huge_frames_option(tmp_path, command):
    job = write_job(tmp_path / "job.yaml", frames="1")
    code, out, err = invoke(command, job, "--frames", HUGE)
    assert_cli_bad(code, err, "--frames", "out of range")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "where, line",
    [("frame: 1, direction", "coats[0].keys[0].curve[0].frame"), ("origin: [2.6", "render.camera.origin")],
)
def test_huge_keyframe_numbers(tmp_path, where, line):
    job = write_job(tmp_path / "job.yaml", frames="1")
    text = job.read_text()
    if where.startswith("origin"):
        text = text.replace("origin: [2.6, 0.9, 2.2]", f"origin: [{{frame: {HUGE}, value: [2.6, 0.9, 2.2]}}]")
    else:
        text = text.replace(where, f"frame: {HUGE}, direction")
    job.write_text(text)
    code, out, err = invoke("validate", job)
    assert_cli_bad(code, err, line, "must be <= 2147483647")


def test_a_frame_set_is_runs_not_frames():
    frames = FrameSet.parse("1-1000000")
    assert frames.runs == ((1, 1, 1_000_000),)
    assert len(frames) == 1_000_000 and frames[0] == 1 and frames[-1] == 1_000_000 and frames[499_999] == 500_000
    assert 777_777 in frames and 0 not in frames and 1_000_001 not in frames and 2.5 not in frames
    assert frames.text() == format_frames(frames) == "1-1000000"
    stepped = FrameSet.parse("1-48x2,100,200-300x50")
    assert list(stepped) == list(range(1, 49, 2)) + [100, 200, 250, 300] == parse_frames("1-48x2,100,200-300x50")
    assert stepped.index(250) == 26 and 47 in stepped and 48 not in stepped
    assert parse_frames(stepped.text()) == list(stepped)
    assert FrameSet.parse("1-10,5-20x2") == parse_frames("1-10,5-20x2") == [*range(1, 12), 13, 15, 17, 19]
    assert frames.around(500_000.5) == [500_000, 500_001] and stepped.around(150) == [100, 200]
    sample = frames.sample(100)
    assert len(sample) == 100 and sample[0] == 1 and sample[-1] == 1_000_000


def test_parsing_a_million_frames_is_quick():
    start = time.monotonic()
    for _ in range(100):
        FrameSet.parse("1-1000000")
    assert time.monotonic() - start < 1


@pytest.mark.parametrize(
    "args", [("validate", "job.yaml"), ("info", "job.yaml"), ("validate", "short.yaml", "--frames", "1-1000000")]
)
def test_a_million_frames_validate_in_seconds(tmp_path, args):
    write_job(tmp_path / "job.yaml", frames="1-1000000")
    write_job(tmp_path / "short.yaml", frames="1")
    start = time.monotonic()
    code, out, err = run_limited(*args, timeout=90, cwd=tmp_path)
    assert code == 0, err
    assert "1000000" in out
    assert time.monotonic() - start < 45  # was about 20 minutes


def test_a_camera_inside_the_body_between_far_keyframes_is_caught(tmp_path):
    job = write_job(tmp_path / "job.yaml", frames="1-1000000")
    inside = "[0.0, 0.15, 0.25]"
    job.write_text(
        job.read_text().replace(
            "origin: [2.6, 0.9, 2.2]",
            "origin: {interpolation: step, curve: [{frame: 1, value: [2.6, 0.9, 2.2]}, "
            f"{{frame: 654321, value: {inside}}}, "
            "{frame: 654322, value: [2.6, 0.9, 2.2]}]}",
        )
    )
    code, out, err = invoke("validate", job)
    assert_cli_bad(code, err, "render.camera.origin", "inside the body at frame 654321")


def test_origin_meeting_target_at_a_far_keyframe_is_caught(tmp_path):
    job = write_job(tmp_path / "job.yaml", frames="1-1000000")
    job.write_text(
        job.read_text().replace(
            "target: [0, 0.1, 0.1]",
            "target: [{frame: 1, value: [0, 0.1, 0.1]}, {frame: 777777, value: [2.6, 0.9, 2.2]}, "
            "{frame: 777778, value: [0, 0.1, 0.1]}]",
        )
    )
    code, out, err = invoke("validate", job)
    assert_cli_bad(code, err, "render.camera", "origin and target are the same point at frame 777777")


def test_short_jobs_still_check_every_frame(tmp_path):
    job = write_job(tmp_path / "job.yaml", frames="1-200")
    job.write_text(
        job.read_text().replace(
            "origin: [2.6, 0.9, 2.2]",
            "origin: {interpolation: step, curve: [{frame: 1, value: [2.6, 0.9, 2.2]}, "
            "{frame: 137, value: [0.0, 0.15, 0.25]},"
            " {frame: 138, value: [2.6, 0.9, 2.2]}]}",
        )
    )
    assert_cli_bad(*invoke("validate", job)[::2], "inside the body at frame 137")


def test_not_text():
    with pytest.raises(FarmcoatError, match="frame range must be text"):
        FrameSet.parse(1.5)
