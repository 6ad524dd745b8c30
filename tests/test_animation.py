"""The throw animation: the drawn shapes are the model's node deflections, the film has the frames
asked for, a CSV with node columns animates as the run did, and bad options are refused."""

import numpy as np
import pytest
from PIL import Image

from switch_casadi import OutputError, ParameterError, SwitchModel, simulate
from switch_casadi.animation import animate, animation_figure, frame_times
from switch_casadi.cli import main
from switch_casadi.result import SimulationResult


@pytest.fixture(scope="module")
def short_throw():
    return simulate(SwitchModel(n_elements=4), t_step=0.1, t_end=3.5, dt=5e-3)


def test_frame_times_follow_fps_and_speed():
    t = np.linspace(0.0, 6.0, 6001)
    assert len(frame_times(t, fps=20, speed=1)) == 121 and len(frame_times(t, fps=20, speed=2)) == 61
    assert frame_times(t, 10, 1)[0] == 0.0 and frame_times(t, 10, 1)[-1] == 6.0


def test_drawn_shapes_are_the_node_deflections(short_throw):
    import matplotlib.pyplot as plt
    k = int(np.searchsorted(short_throw.t, 2.0))
    fig, update = animation_figure(short_throw, spacing_mm=300.0)
    update(short_throw.t[k])
    lines = {line.get_label(): line for line in fig.axes[0].get_lines()}
    assert np.allclose(lines["blade A"].get_ydata(), 1e3 * short_throw.deflection["A"][k], rtol=0, atol=1e-9)
    assert np.allclose(lines["blade B"].get_ydata(), 1e3 * short_throw.deflection["B"][k] - 300.0, atol=1e-9)
    plt.close(fig)
    # exaggerated bending: the chord heel-to-toe is kept, the deviation from it multiplied
    fig, update = animation_figure(short_throw, exaggeration=5.0)
    update(short_throw.t[k])
    w = 1e3 * short_throw.deflection["A"][k]
    x = np.linspace(0.0, 1.0, len(w))
    chord = w[0] + (w[-1] - w[0]) * x
    drawn = next(line for line in fig.axes[0].get_lines() if line.get_label() == "blade A").get_ydata()
    assert np.allclose(drawn, chord + 5.0 * (w - chord), atol=1e-9)
    plt.close(fig)


def test_gif_has_the_frames_and_the_blades_move(short_throw, tmp_path):
    path = tmp_path / "throw.gif"
    calls = []
    assert short_throw.animate(path, fps=4, speed=1, progress=lambda i, n: calls.append((i, n))) == path.resolve()
    n = len(frame_times(short_throw.t, 4, 1))
    assert calls[-1] == (n, n)
    with Image.open(path) as film:
        assert film.n_frames == n
        first = np.asarray(film.convert("RGB"), dtype=float)
        film.seek(n - 1)
        last = np.asarray(film.convert("RGB"), dtype=float)
    assert np.mean(np.abs(first - last)) > 1.0      # the blades moved 100 mm between the first and last frame
    assert list(tmp_path.iterdir()) == [path]       # no temporary folder left


def test_csv_with_nodes_animates_as_the_run(short_throw, tmp_path):
    csv = tmp_path / "run.csv"
    short_throw.to_csv(csv, nodes=True)
    back = SimulationResult.from_csv(csv)
    for blade in ("A", "B"):
        assert np.allclose(back.deflection[blade], short_throw.deflection[blade], rtol=1e-9, atol=1e-15)
    plain = tmp_path / "plain.csv"
    short_throw.to_csv(plain)
    with pytest.raises(ParameterError, match=r"no node deflections.*--nodes"):
        SimulationResult.from_csv(plain).deflection  # noqa: B018


@pytest.mark.parametrize("options, match", [({"fps": 0}, "fps = 0"), ({"speed": -1.0}, "speed = -1.0"),
                                            ({"exaggeration": float("nan")}, "exaggeration = nan")])
def test_bad_options_are_refused(short_throw, tmp_path, options, match):
    with pytest.raises(ParameterError, match=match):
        animate(short_throw, tmp_path / "a.gif", **options)


def test_wrong_format_refused(short_throw, tmp_path):
    with pytest.raises(OutputError, match="avi"):
        animate(short_throw, tmp_path / "a.avi")


def test_cli_animates_a_csv_and_refuses_one_without_nodes(short_throw, tmp_path, capsys):
    csv, plain, gif = tmp_path / "run.csv", tmp_path / "plain.csv", tmp_path / "throw.gif"
    short_throw.to_csv(csv, nodes=True)
    short_throw.to_csv(plain)
    assert main(["animate", str(csv), "--out", str(gif), "--fps", "2"]) == 0
    assert gif.exists() and f"wrote {gif}" in capsys.readouterr().err
    assert main(["animate", str(plain), "--out", str(tmp_path / "b.gif")]) == 2
    err = capsys.readouterr().err
    assert "no node deflections" in err and "Traceback" not in err and not (tmp_path / "b.gif").exists()
