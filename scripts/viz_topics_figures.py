"""The README's pictures of the viz node's standard topics, drawn from a recorded bag.

    .venv/bin/python scripts/viz_topics_figures.py BAG.mcap [--out docs/img] [--cpi K]

Every picture is a message of the bag decoded with mcap-ros2-support (the bag's own schemas), not
recomputed: ``viz_images.png`` the rgb8 Images of one CPI (BS and every Eve) as their pixels,
``viz_scene.png`` the MarkerArray of that CPI drawn with matplotlib (x-y, metres; the antennas in
a second panel), ``viz_numbers.png`` the std_msgs topics over the CPIs (what PlotJuggler plots).
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt
import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def read(bag: Path) -> dict[str, list]:
    out = defaultdict(list)
    with open(bag, 'rb') as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if channel.topic.startswith('/maisac/viz/'):
                out[channel.topic].append(msg)
    return out


def _rgba(c) -> tuple[float, float, float, float]:
    return (c.r, c.g, c.b, c.a)


def images(msgs: dict[str, list], cpi: int, path: Path) -> None:
    rgb_topics = sorted(t for t in msgs if t.endswith('/map_rgb'))
    rgb_topics.sort(key=lambda t: (t != '/maisac/viz/bs/map_rgb', t))
    fig, axes = plt.subplots(1, len(rgb_topics), figsize=(3.2 * len(rgb_topics), 3.4), squeeze=False)
    for ax, topic in zip(axes[0], rgb_topics, strict=True):
        m = msgs[topic][cpi]
        pixels = np.frombuffer(bytes(m.data), np.uint8).reshape(m.height, m.width, 3)
        ax.imshow(pixels, interpolation='nearest')  # the message's pixels as they are
        ax.set_title(f'{topic}\n{m.encoding} {m.width}x{m.height}', fontsize=7)
        ax.set_xlabel('Doppler bin ->', fontsize=7)
        ax.set_ylabel('<- delay bin (row 0 = delay 0)', fontsize=7)
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f'rgb8 Images of CPI {cpi} decoded from the bag (true bin: red frame, dummy: white)', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def scene(msgs: dict[str, list], cpi: int, path: Path) -> None:
    markers = msgs['/maisac/viz/scene'][cpi].markers
    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(11, 5))
    for m in markers:
        if m.ns == 'clear':
            continue
        colour = _rgba(m.color)
        pts = np.array([[p.x, p.y] for p in m.points]) if len(m.points) else None
        target = zoom if m.ns.startswith(('antenna_', 'trajectory_', 'region_')) else ax
        if m.type == 4:  # LINE_STRIP
            target.plot(pts[:, 0], pts[:, 1], '-', color=colour, lw=0.8)
        elif m.type == 7:  # SPHERE_LIST
            size = 6 if m.ns.startswith('antenna_') else (12 if m.ns == 'eve_grid' else 60)
            target.scatter(pts[:, 0], pts[:, 1], s=size, color=colour, edgecolors='k', linewidths=0.3, label=None)
            if m.ns in ('dl_users', 'ul_users'):
                for i, (x, y) in enumerate(pts):
                    target.annotate(
                        f'{m.ns[:2].upper()} {i}', (x, y), textcoords='offset points', xytext=(5, 5), fontsize=7
                    )
        elif m.type == 2:  # SPHERE
            p = m.pose.position
            # the decision spheres stand above Eve (z): drawn beside her so they can be told apart
            shift = 0.9 * m.id + 0.9 if m.ns == 'eve_decision' else 0.0
            target.scatter([p.x + shift], [p.y], s=90, color=colour, edgecolors='k', linewidths=0.5, zorder=3)
            if m.ns in ('bs', 'target', 'eve'):
                target.annotate(m.ns, (p.x, p.y), textcoords='offset points', xytext=(6, -10), fontsize=8)
        elif m.type == 9:  # TEXT_VIEW_FACING
            p = m.pose.position
            ax.annotate(m.text, (p.x, p.y), textcoords='offset points', xytext=(-10, 14 + 10 * m.id), fontsize=7)
    ax.set_aspect('equal')
    ax.set_title(
        "the scene [m]: BS, target, DL/UL users, Eve grid (grey), Eve and her detectors' decisions", fontsize=8
    )
    zoom.set_aspect('equal')
    zoom.set_title('regions C_t / C_r, each antenna per pulse (dots) and its trajectory [m]', fontsize=8)
    for a in (ax, zoom):
        a.set_xlabel('x [m]')
        a.set_ylabel('y [m]')
        a.grid(alpha=0.3)
    fig.suptitle(f'/maisac/viz/scene of CPI {cpi} (visualization_msgs/MarkerArray, frame "map") decoded from the bag, '
                 'drawn with matplotlib', fontsize=9)  # fmt: skip
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def numbers(msgs: dict[str, list], path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    sinr = np.array([list(m.data) for m in msgs['/maisac/viz/dl_sinr_db']])
    for k in range(sinr.shape[1]):
        axes[0].plot(sinr[:, k], 'o-', ms=3, label=f'DL user {k}')
    axes[0].set_title('/maisac/viz/dl_sinr_db [dB]', fontsize=8)
    axes[1].plot([m.data for m in msgs['/maisac/viz/psi_e']], 'o-', ms=3)
    axes[1].set_title('/maisac/viz/psi_e', fontsize=8)
    for topic in sorted(t for t in msgs if t.endswith('/decision')):
        axes[2].plot([m.data for m in msgs[topic]], 'o-', ms=3, label=topic.split('/')[-2])
    axes[2].set_yticks([-1, 0, 1, 2], ['none', 'other', 'true', 'dummy'])
    axes[2].set_title('/maisac/viz/eve/<label>/decision', fontsize=8)
    for a in axes:
        a.set_xlabel('message (one per CPI)')
        a.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=7)
    fig.suptitle('the std_msgs topics decoded from the bag, drawn with matplotlib (what PlotJuggler plots)', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('bag', type=Path)
    ap.add_argument('--out', type=Path, default=Path('docs/img'))
    ap.add_argument('--cpi', type=int, default=-1, help='the message index to draw (default: the last)')
    args = ap.parse_args()
    msgs = read(args.bag)
    args.out.mkdir(parents=True, exist_ok=True)
    images(msgs, args.cpi, args.out / 'viz_images.png')
    scene(msgs, args.cpi, args.out / 'viz_scene.png')
    numbers(msgs, args.out / 'viz_numbers.png')
    print(f'wrote {", ".join(str(args.out / n) for n in ("viz_images.png", "viz_scene.png", "viz_numbers.png"))}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
