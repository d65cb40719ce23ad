"""Pictures with many robots: distinct colours, natural legend order beside the map, link
markers that do not pile up."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from usar_swarm.base.reports import (  # noqa: E402
    cluster_points,
    legend_beside,
    natural_key,
    plot_trajectories,
    robot_styles,
)
from world_server.coverage import draw_team_map  # noqa: E402

TWELVE = [f"r{i}" for i in range(12, 0, -1)]


def test_robot_names_sort_naturally():
    assert sorted(["r10", "r2", "r1", "r11", "r3"], key=natural_key) == [
        "r1",
        "r2",
        "r3",
        "r10",
        "r11",
    ]
    assert sorted(["scout_b2", "scout_a10", "scout_a9"], key=natural_key) == [
        "scout_a9",
        "scout_a10",
        "scout_b2",
    ]


def test_every_robot_of_a_large_team_has_its_own_style():
    for n in (3, 10, 12, 20, 40):
        styles = robot_styles([f"r{i + 1}" for i in range(n)])
        looks = {(tuple(np.round(c, 3)), ls) for c, ls in styles.values()}
        assert len(looks) == n, n
    colours = {tuple(np.round(c, 3)) for c, _ in robot_styles(TWELVE).values()}
    assert len(colours) == 12


def test_the_legend_lists_robots_in_order_beside_the_map():
    fig, ax = plt.subplots(figsize=(5, 5))
    trajectories = {n: np.array([[0.0, k], [5.0, k]]) for k, n in enumerate(TWELVE)}
    plot_trajectories(ax, trajectories)
    legend = legend_beside(ax)
    fig.canvas.draw()
    assert [t.get_text() for t in legend.get_texts()] == [f"r{i}" for i in range(1, 13)]
    assert legend.get_window_extent().x0 >= ax.get_window_extent().x1
    plt.close(fig)


def test_link_events_at_one_spot_become_one_marker():
    rng = np.random.default_rng(0)
    start = rng.uniform(-0.2, 0.2, size=(300, 2))  # 300 link changes while leaving the start
    later = np.array([[5.1, 5.1], [8.2, 1.1]])
    spots = cluster_points([*map(tuple, start), *map(tuple, later)], cell_m=0.5)
    assert len(spots) <= 4 + 2
    assert spots[:, 2].sum() == 302
    assert {(5.1, 5.1, 1.0), (8.2, 1.1, 1.0)} <= {tuple(np.round(r, 3)) for r in spots}
    assert cluster_points([], cell_m=0.5).shape == (0, 3)


def test_a_twelve_robot_team_map_keeps_the_legend_off_the_map(tmp_path):
    state = np.zeros((200, 200), dtype=np.int8)
    trajectories = {
        n: np.column_stack([np.linspace(0, 10, 50), np.linspace(-9, 9, 50), np.full(50, k - 6.0)])
        for k, n in enumerate(TWELVE)
    }
    events = [("link_up", 0.1, 0.01 * k, 0.0) for k in range(66)]
    events += [("link_down", 3.0, 2.0, 2.0)] * 40
    out = tmp_path / "team_map.png"
    draw_team_map(
        out,
        state=state,
        reachable=np.ones_like(state, dtype=bool),
        origin=(-10.0, -10.0),
        resolution=0.1,
        trajectories=trajectories,
        link_events=events,
        title="12 robots",
    )
    image = plt.imread(out)
    height, width = image.shape[:2]
    assert width > 1.2 * height  # the legend sits beside the square map, not on it
