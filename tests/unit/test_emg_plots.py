"""`teleop emg bench --plot`'s picture of real sessions, drawn in this process."""

import struct
from pathlib import Path

from common.myo_readings import load_session
from services.emg.configs import detector_config
from teleop.emg.bench import within_session, within_session_model
from teleop.emg.plots import plot_scores, plot_timeline
from tests.emg_data import session_dir


def png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    return struct.unpack(">II", data[16:24])


def test_a_timeline_has_a_row_pair_per_segment_and_the_scores_a_panel_per_protocol(tmp_path):
    session = load_session(session_dir("32185-2"))
    model, test, _ = within_session_model(session, detector_config("robust"))
    width, height = png_size(plot_timeline("32185-2", test, model, tmp_path / "t.png"))
    one_width, one_height = png_size(plot_timeline("32185-2", test[1:], model, tmp_path / "t1.png"))
    assert width == one_width and height > 1.8 * one_height  # two segments: twice the rows
    result = within_session([session], detector_config("robust"), "robust")
    assert png_size(plot_scores([result], tmp_path / "s.png"))[0] > 500
