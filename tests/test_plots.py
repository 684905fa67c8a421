"""``flatnav plot``: the paper's figures from recordings of the paper and gust missions,
checked as images (real PNGs with plotted data, not blank), under the Agg backend."""
import numpy as np
import pytest
from PIL import Image

from flatnav_app.cli import main as flatnav_main
from services.inproc import run_inproc
from services.scenarios import load_scenario

FIGURES = ("fig5_image_path.png", "fig6_references.png", "fig7_altitude.png",
           "fig8_cartesian.png", "fig11_image_trajectory.png", "fig10_camera.png")


@pytest.fixture(scope="module", params=["paper", "gust"])
def plotted(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param)
    run_inproc(load_scenario(request.param)[1], out, progress=False)
    assert flatnav_main(["plot", str(out / "flight.mcap")]) == 0
    return out / "plots"


@pytest.mark.parametrize("name", FIGURES)
def test_each_figure_is_an_image_with_data(plotted, name):
    img = np.asarray(Image.open(plotted / name).convert("RGB"), float)
    h, w, _ = img.shape
    assert w >= 600 and h >= 200
    assert img.std() > 10                                   # not a blank canvas
    colours = {tuple(p) for p in img.reshape(-1, 3)[::7].astype(int)}
    assert len(colours) > 50                                # lines, text, axes


def test_the_camera_strip_draws_the_zone_the_estimate_and_the_path(plotted):
    img = np.asarray(Image.open(plotted / "fig10_camera.png").convert("RGB")).astype(int)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    red = (r > 200) & (g < 60) & (b < 60)
    yellow = (r > 180) & (g > 180) & (b < 80)
    assert red.sum() > 500 and yellow.sum() > 300


def test_plot_refuses_what_is_not_a_flight(tmp_path, capsys):
    assert flatnav_main(["plot", str(tmp_path / "nope.mcap")]) == 2
    (tmp_path / "x.mcap").write_bytes(b"not mcap")
    assert flatnav_main(["plot", str(tmp_path / "x.mcap")]) == 2
    assert "error" in capsys.readouterr().err


def test_the_report_links_every_figure_and_shows_metrics_and_phases(plotted):
    import html.parser

    page = (plotted / "index.html").read_text()
    images = []

    class Images(html.parser.HTMLParser):
        def handle_starttag(self, tag, attrs):
            if tag == "img":
                images.append(dict(attrs)["src"])

    Images().feed(page)
    assert sorted(images) == sorted(FIGURES)
    assert all((plotted / src).is_file() for src in images)
    assert "rms_xy_m" in page and "<td>track</td>" in page and "<td>done</td>" in page


@pytest.mark.integration
def test_the_report_opens_in_a_real_browser(plotted, tmp_path):
    """Headless Chromium (Debian's package; `make test` installs it): every image loads,
    no console error, and the screenshot is not blank."""
    import shutil
    import subprocess

    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    assert browser, "no chromium on PATH: `make test` installs it (apt-get install chromium)"
    shot = tmp_path / "report.png"

    def chromium(*args):
        run = subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu",
                              "--hide-scrollbars", "--enable-logging=stderr", "--v=0",
                              "--window-size=1400,7000", "--virtual-time-budget=5000",
                              f"--user-data-dir={tmp_path / 'profile'}", *args,
                              (plotted / "index.html").as_uri()],
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 0, run.stderr[-2000:]
        return run

    dom = chromium("--dump-dom")
    console = [line for line in dom.stderr.splitlines() if ":CONSOLE" in line]
    assert console == []                                    # no console message at all
    assert f'data-images-loaded="{len(FIGURES)}"' in dom.stdout
    assert 'data-images-broken="0"' in dom.stdout
    chromium(f"--screenshot={shot}")
    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.std() > 20
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    assert ((r > 200) & (g < 60) & (b < 60)).sum() > 500    # the camera strip's red zones
    assert ((b > 150) & (r < 80) & (g < 140)).sum() > 500   # the plotted blue lines
