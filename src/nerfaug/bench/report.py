"""Pictures and pages people look at: frame strips (PNG), bar charts (SVG), markdown and HTML reports."""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from nerfaug.data.atomic import write_bytes_atomic


write_atomic = write_bytes_atomic


def save_json(path: Path, obj) -> Path:
    return write_atomic(path, json.dumps(obj, indent=2, default=float) + "\n")


def save_png(path: Path, img: np.ndarray) -> Path:
    import imageio.v3 as iio

    return write_atomic(path, iio.imwrite("<bytes>", np.asarray(img, dtype=np.uint8), extension=".png"))


def frame_strip(rows: list[list[np.ndarray]], gap: int = 2, scale: int = 1) -> np.ndarray:
    """rows of equally sized uint8 images (H, W, 3) or masks (H, W) -> one uint8 grid image, white gaps."""
    def rgb(x):
        x = np.asarray(x)
        x = np.repeat(x[..., None], 3, -1) if x.ndim == 2 else x
        return np.kron(x, np.ones((scale, scale, 1), dtype=x.dtype)) if scale > 1 else x

    rows = [[rgb(x) for x in r] for r in rows]
    H, W = rows[0][0].shape[:2]
    ncol = max(len(r) for r in rows)
    out = np.full((len(rows) * (H + gap) - gap, ncol * (W + gap) - gap, 3), 255, np.uint8)
    for i, r in enumerate(rows):
        for j, x in enumerate(r):
            out[i * (H + gap): i * (H + gap) + H, j * (W + gap): j * (W + gap) + W] = x
    return out


def save_gif(path: Path, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    import imageio.v3 as iio

    data = iio.imwrite("<bytes>", np.stack(frames).astype(np.uint8), extension=".gif", duration=1000 / fps, loop=0)
    return write_atomic(path, data)


def bar_chart_svg(groups: list[str], series: dict[str, list[tuple[float, float, float]]], title: str,
                  width: int = 640, height: int = 260) -> str:
    """Grouped bars with 95% CI whiskers: series name -> [(value, lo, hi)] per group, values in [0, 1]."""
    colors = ["#8c8c8c", "#d9534f", "#5b9bd5", "#f0ad4e", "#5cb85c"]
    left, bottom, top = 40, 40, 30
    plot_h = height - bottom - top
    gw = (width - left - 10) / max(1, len(groups))
    bw = gw * 0.8 / max(1, len(series))
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" font-family="sans-serif" '
             f'font-size="11"><text x="{width / 2}" y="16" text-anchor="middle" font-size="13">{html.escape(title)}</text>']
    for k in range(0, 11, 2):
        y = top + plot_h * (1 - k / 10)
        parts.append(f'<line x1="{left}" x2="{width - 10}" y1="{y:.1f}" y2="{y:.1f}" stroke="#ddd"/>'
                     f'<text x="{left - 4}" y="{y + 4:.1f}" text-anchor="end">{k * 10}%</text>')
    for gi, g in enumerate(groups):
        x0 = left + gi * gw + gw * 0.1
        parts.append(f'<text x="{left + gi * gw + gw / 2:.1f}" y="{height - bottom + 16}" text-anchor="middle">'
                     f'{html.escape(g)}</text>')
        for si, (name, vals) in enumerate(series.items()):
            v, lo, hi = vals[gi]
            x = x0 + si * bw
            y = top + plot_h * (1 - v)
            c = colors[si % len(colors)]
            parts.append(f'<rect x="{x:.1f}" y="{y:.1f}" width="{bw * 0.9:.1f}" height="{plot_h * v:.1f}" fill="{c}"/>')
            xc = x + bw * 0.45
            parts.append(f'<line x1="{xc:.1f}" x2="{xc:.1f}" y1="{top + plot_h * (1 - hi):.1f}" '
                         f'y2="{top + plot_h * (1 - lo):.1f}" stroke="#222"/>')
    for si, name in enumerate(series):
        parts.append(f'<rect x="{left + si * 130}" y="{height - 16}" width="10" height="10" fill="{colors[si % len(colors)]}"/>'
                     f'<text x="{left + si * 130 + 14}" y="{height - 7}">{html.escape(name)}</text>')
    parts.append("</svg>")
    return "".join(parts)


def markdown_table(header: list[str], rows: list[list]) -> str:
    fmt = lambda v: f"{v:.3g}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


def html_table(header: list[str], rows: list[list]) -> str:
    fmt = lambda v: f"{v:.3g}" if isinstance(v, float) else html.escape(str(v))  # noqa: E731
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join("<tr>" + "".join(f"<td>{fmt(v)}</td>" for v in r) + "</tr>" for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def html_page(title: str, sections: list[tuple[str, str]]) -> str:
    """sections: (heading, inner HTML). Self-contained apart from images referenced by relative path."""
    css = ("body{font-family:sans-serif;max-width:1000px;margin:2em auto;color:#222}table{border-collapse:collapse;"
           "margin:1em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}th{background:#f4f4f4}"
           "img{image-rendering:pixelated;max-width:100%}code{background:#f4f4f4;padding:1px 4px}")
    body = "".join(f"<h2>{html.escape(h)}</h2>{inner}" for h, inner in sections)
    return f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title><style>{css}</style>" \
           f"</head><body><h1>{html.escape(title)}</h1>{body}</body></html>"


def print_tables(tables: dict[str, tuple[list[str], list[list]]], min_width: int = 200):
    """Print {title: (header, rows)} as rich tables; returns the console (for what the caller prints after)."""
    from rich.console import Console
    from rich.table import Table

    con = Console(width=max(Console().width, min_width))
    for title, (header, rows) in tables.items():
        tab = Table(title=title)
        for c in header:
            tab.add_column(c)
        for r in rows:
            tab.add_row(*[str(v) for v in r])
        con.print(tab)
    return con
