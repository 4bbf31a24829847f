"""The report of a campaign: PNG plots and one self-contained HTML page (images inlined).

* ``envelope.png`` - success rate against current speed (radius) and the direction the current
  flows towards (clockwise from north): the mission's current envelope;
* ``distributions.png`` - cross-track error, time and energy, successes and failures apart;
* ``sensitivity.png`` - the varied factors ranked by their effect on success.

Sensitivity measure: the correlation ratio eta^2 = Var(E[success | factor]) / Var(success),
estimated by binning the factor (its grid values, or up to 10 equal-count bins of a drawn
factor). It is the first-order Sobol index S_i of the factor, estimated from the given cases
("given data" estimator, no special sampling design needed: grids and Monte Carlo alike), and
unlike a rank correlation it sees effects that are not monotone, such as the current direction
(a circle) or a gain with an optimum. Binning lets eta^2 of a factor without effect be about
(bins - 1) / (cases - 1) by chance; the page prints that floor next to each value. Spearman's rank
correlation with success is shown beside it for the sign of a monotone effect.
"""
from __future__ import annotations

import base64
import html
import math
from pathlib import Path

import numpy as np

from .cases import varied
from .rerun import command

MAX_BINS = 10
WORST = 10


def _bins(values: np.ndarray, max_bins: int = MAX_BINS) -> np.ndarray:
    """Bin index of each value: one bin per distinct value when there are few, else equal-count
    bins."""
    distinct = np.unique(values)
    if len(distinct) <= max_bins:
        return np.searchsorted(distinct, values)
    edges = np.unique(np.quantile(values, np.linspace(0, 1, max_bins + 1)[1:-1]))
    return np.searchsorted(edges, values, side="right")


def correlation_ratio(x: np.ndarray, y: np.ndarray) -> tuple[float, int]:
    """(eta^2 of y given the bins of x, number of bins); NaN when y does not vary."""
    y = y.astype(float)
    var = y.var()
    b = _bins(x)
    n_bins = int(b.max()) + 1 if len(b) else 0
    if not var > 0:
        return math.nan, n_bins
    between = sum((b == k).sum() * (y[b == k].mean() - y.mean()) ** 2 for k in range(n_bins)
                  if (b == k).any()) / len(y)
    return float(between / var), n_bins


def sensitivity(df, factors: list[str]) -> list[dict]:
    """One entry per varied factor, largest eta^2 first."""
    y = df["success"].astype(float).to_numpy()
    out = []
    for name in factors:
        x = df[name].astype(float).to_numpy()
        eta2, n_bins = correlation_ratio(x, y)
        rho = math.nan
        if np.ptp(x) > 0 and np.ptp(y) > 0:  # pandas' Spearman (average ranks), as scipy's
            rho = float(df[[name, "success"]].astype(float).corr(method="spearman").iloc[0, 1])
        floor = (n_bins - 1) / max(len(y) - 1, 1)
        out.append({"factor": name, "eta2": eta2, "floor": floor, "spearman": rho, "bins": n_bins})
    return sorted(out, key=lambda r: -1.0 if math.isnan(r["eta2"]) else -r["eta2"])


def envelope_table(df) -> list[dict]:
    """The current envelope in numbers, per direction the current flows towards (its grid
    values, or 30-degree sectors of drawn ones): the largest speed up to which every case at
    that speed and below succeeded, and the success rate at each speed above it."""
    speed = df["current_speed_mps"].astype(float).to_numpy()
    direction = np.mod(df["current_direction_deg"].astype(float).to_numpy(), 360.0)
    ok = df["success"].astype(bool).to_numpy()
    d_vals = np.unique(direction)
    centres = d_vals if len(d_vals) <= 24 else np.arange(0.0, 360.0, 30.0)
    d_idx = np.argmin(np.abs(((direction[:, None] - centres[None, :]) + 180.0) % 360.0 - 180.0), axis=1)
    s_vals = np.unique(speed)
    s_key = speed if len(s_vals) <= 12 else None
    out = []
    for i, centre in enumerate(centres):
        sel = d_idx == i
        if not sel.any():
            continue
        if s_key is None:  # drawn speeds: the fastest before the slowest failure
            fails = speed[sel & ~ok]
            safe = speed[sel & ok & (speed < (fails.min() if len(fails) else np.inf))]
            out.append({"direction_deg": float(centre), "all_succeed_up_to_mps":
                        float(safe.max()) if len(safe) else None, "above": []})
            continue
        up_to, above, broken = None, [], False
        for v in s_vals:
            at = sel & (speed == v)
            if not at.any():
                continue
            rate = float(ok[at].mean())
            if not broken and rate == 1.0:
                up_to = float(v)
            else:
                broken = True
                above.append((float(v), rate))
        out.append({"direction_deg": float(centre), "all_succeed_up_to_mps": up_to, "above": above})
    return out


# ------------------------------------------------------------------------------- figures
def figure_envelope(df, title: str = ""):
    """Success rate on a polar grid: direction the current flows towards, speed as radius."""
    from matplotlib.figure import Figure

    speed = df["current_speed_mps"].astype(float).to_numpy()
    direction = np.mod(df["current_direction_deg"].astype(float).to_numpy(), 360.0)
    ok = df["success"].astype(float).to_numpy()
    s_vals = np.unique(speed)
    if len(s_vals) <= 12:  # a grid: a ring per speed
        step = np.min(np.diff(s_vals)) if len(s_vals) > 1 else max(s_vals[0], 0.1)
        s_edges = np.concatenate([[max(s_vals[0] - step / 2, 0.0)], (s_vals[1:] + s_vals[:-1]) / 2,
                                  [s_vals[-1] + step / 2]])
    else:
        s_edges = np.linspace(speed.min(), speed.max() + 1e-9, 9)
    d_vals = np.unique(direction)
    if len(d_vals) <= 24:  # a grid: a sector centred on each direction
        width = 360.0 / len(d_vals) if len(d_vals) > 1 else 360.0
        d_centres = d_vals
    else:
        width = 30.0
        d_centres = np.arange(0.0, 360.0, width)
    # sector of each case: the nearest centre on the circle
    diff = np.abs(((direction[:, None] - d_centres[None, :]) + 180.0) % 360.0 - 180.0)
    d_idx = np.argmin(diff, axis=1)
    s_idx = np.clip(np.searchsorted(s_edges, speed, side="right") - 1, 0, len(s_edges) - 2)
    rate = np.full((len(d_centres), len(s_edges) - 1), np.nan)
    count = np.zeros_like(rate)
    for i in range(len(d_centres)):
        for j in range(len(s_edges) - 1):
            sel = (d_idx == i) & (s_idx == j)
            if sel.any():
                rate[i, j] = ok[sel].mean()
                count[i, j] = sel.sum()
    fig = Figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="polar")
    ax.set_theta_zero_location("N")
    ax.set_theta_direction(-1)  # clockwise, as a compass
    cmap = __import__("matplotlib").colormaps["RdYlGn"]
    for i, centre in enumerate(d_centres):
        for j in range(len(s_edges) - 1):
            if math.isnan(rate[i, j]):
                continue
            ax.bar(math.radians(centre), s_edges[j + 1] - s_edges[j], width=math.radians(width),
                   bottom=s_edges[j], color=cmap(rate[i, j]), edgecolor="white", linewidth=0.5)
    ax.set_rlim(0.0, s_edges[-1])
    if len(s_vals) <= 12:
        ax.set_rticks(s_vals[s_vals > 0], [f"{v:g}" for v in s_vals[s_vals > 0]], fontsize="small")
    ax.set_rlabel_position(202.5)
    for label in ax.get_yticklabels():  # readable over a red or green ring
        label.set_bbox({"facecolor": "white", "alpha": 0.75, "linewidth": 0, "pad": 1})
    ax.set_ylabel("current speed (m/s)", labelpad=28)
    ax.set_title(f"{title}\nsuccess rate against the current (direction it flows towards)".strip(),
                 pad=18)
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    fig.colorbar(ScalarMappable(Normalize(0, 1), cmap), ax=ax, pad=0.1, shrink=0.8,
                 label="success rate")
    return fig


def figure_distributions(df, title: str = ""):
    from matplotlib.figure import Figure
    from matplotlib.ticker import MaxNLocator

    fig = Figure(figsize=(11, 3.6))
    axes = fig.subplots(1, 3)
    ok = df["success"].astype(bool).to_numpy()
    for ax, (col, label) in zip(axes, (("max_cross_track_m", "max cross-track error (m)"),
                                       ("duration_s", "mission time (s)"),
                                       ("energy_wh", "energy (Wh)"))):
        v = df[col].astype(float).to_numpy()
        good = np.isfinite(v)
        if not good.any():
            ax.set_visible(False)
            continue
        bins = np.histogram_bin_edges(v[good], bins=30)
        ax.hist([v[good & ok], v[good & ~ok]], bins=bins, stacked=True, color=["C2", "C3"],
                label=["success", "failure"])
        ax.set_xlabel(label)
        ax.set_ylabel("cases")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))  # counts: no 2.5 cases
        ax.grid(True, alpha=0.4)
    axes[0].legend(fontsize="small")
    fig.suptitle(f"{title} distributions".strip())
    fig.tight_layout()
    return fig


def figure_sensitivity(ranked: list[dict], title: str = ""):
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 0.45 * max(len(ranked), 2) + 1.4))
    ax = fig.subplots()
    names = [r["factor"] for r in ranked][::-1]
    eta = [0.0 if math.isnan(r["eta2"]) else r["eta2"] for r in ranked][::-1]
    floor = [r["floor"] for r in ranked][::-1]
    y = np.arange(len(names))
    ax.barh(y, eta, color="C0", label="η² (first-order Sobol index, binned)")
    ax.scatter(floor, y, marker="|", s=200, color="k", label="chance level (bins-1)/(n-1)")
    ax.set_yticks(y, names)
    ax.set_xlim(0, 1)
    ax.set_xlabel("share of the variance of success explained by the factor alone")
    ax.grid(True, axis="x", alpha=0.4)
    ax.legend(loc="lower right", fontsize="small")
    ax.set_title(f"{title} factors ranked by their effect on success".strip())
    fig.tight_layout()
    return fig


# ---------------------------------------------------------------------------------- page
def _img(path: Path) -> str:
    data = base64.b64encode(path.read_bytes()).decode()
    return f'<img src="data:image/png;base64,{data}" alt="{html.escape(path.name)}">'


def _fmt(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return "" if math.isnan(v) else f"{v:.4g}"
    return html.escape(str(v))


def write_report(store) -> Path:
    """Plots and report.html into ``store.dir/report``; returns the HTML file."""
    campaign = store.campaign()
    df = store.table()
    out = store.dir / "report"
    out.mkdir(exist_ok=True)
    title = campaign.name
    n = len(df)
    if n == 0:
        page = out / "report.html"
        page.write_text(f"<html><body><h1>{html.escape(title)}</h1><p>No case finished yet.</p></body></html>\n")
        return page
    factors = [f for f in varied(campaign) if f in df.columns]
    figures = []
    if {"current_speed_mps", "current_direction_deg"} <= set(factors):
        figures.append(("envelope.png", figure_envelope(df, title),
                        "Success rate per current speed (rings) and direction the current flows "
                        "towards (sectors, clockwise from north)."))
    figures.append(("distributions.png", figure_distributions(df, title),
                    "Successes (green) and failures (red), stacked."))
    ranked = sensitivity(df, factors) if factors else []
    if ranked:
        figures.append(("sensitivity.png", figure_sensitivity(ranked, title),
                        "η² = Var(E[success | factor]) / Var(success), the first-order Sobol "
                        "index estimated by binning the factor; the tick is its chance level."))
    for name, fig, _ in figures:
        fig.savefig(out / name, dpi=110, bbox_inches="tight")
    ok = df["success"].astype(bool)
    reasons = df.loc[~ok, "failure_reason"].str.replace(r"[0-9.]+", "#", regex=True).value_counts()
    worst = df.assign(_ok=ok).sort_values(["_ok", "max_cross_track_m"], ascending=[True, False],
                                          na_position="first").head(WORST)
    show = ["case_id", "mission", *factors, "completed", "max_cross_track_m", "duration_s",
            "energy_wh", "failure_reason"]
    parts = [f"<h1>{html.escape(title)}</h1>",
             f"<p>{n} of {campaign.n_cases} cases; success {ok.sum()} ({100 * ok.mean():.1f}%). "
             f"Criterion: {html.escape(str(campaign.success))}. Missions: "
             f"{html.escape(', '.join(m.name for m in campaign.missions))}.</p>"]
    for name, _, caption in figures:
        parts += [f"<figure>{_img(out / name)}<figcaption>{html.escape(caption)}</figcaption></figure>"]
    if {"current_speed_mps", "current_direction_deg"} <= set(factors):
        env = envelope_table(df)
        ups = [e["all_succeed_up_to_mps"] for e in env]
        floor = min((u if u is not None else -1.0) for u in ups)
        parts.append("<h2>Current envelope</h2><p>Every case succeeded up to "
                     + (f"<b>{floor:g} m/s</b> in every direction" if floor >= 0 else
                        "<b>no current speed</b> in some direction")
                     + ". Per direction the current flows towards (clockwise from north): the "
                     "fastest current up to which every case succeeded, then the success rate at "
                     "each faster one.</p><table><tr><th>direction (deg)</th><th>all succeed up "
                     "to (m/s)</th><th>above it: speed (m/s) success rate</th></tr>")
        for e in env:
            up = "none" if e["all_succeed_up_to_mps"] is None else f"{e['all_succeed_up_to_mps']:g}"
            above = ", ".join(f"{v:g}: {100 * r:.0f}%" for v, r in e["above"])
            parts.append(f"<tr><td>{e['direction_deg']:g}</td><td>{up}</td><td>{above}</td></tr>")
        parts.append("</table>")
    if ranked:
        parts.append("<h2>Sensitivity of success</h2><table><tr><th>factor</th><th>η²</th>"
                     "<th>chance level</th><th>Spearman ρ</th><th>bins</th></tr>")
        parts += [f"<tr><td>{r['factor']}</td><td>{_fmt(r['eta2'])}</td><td>{_fmt(r['floor'])}</td>"
                  f"<td>{_fmt(r['spearman'])}</td><td>{r['bins']}</td></tr>" for r in ranked]
        parts.append("</table>")
    if len(reasons):
        parts.append("<h2>Failure reasons</h2><table><tr><th>reason (numbers as #)</th><th>cases</th></tr>")
        parts += [f"<tr><td>{html.escape(r)}</td><td>{c}</td></tr>" for r, c in reasons.items()]
        parts.append("</table>")
    parts.append("<h2>Worst cases</h2><p>Failures first, then the largest cross-track error. "
                 "Each command flies the case again with the full outputs of "
                 "<code>ruvifist-hil run</code>.</p><table><tr>"
                 + "".join(f"<th>{html.escape(c)}</th>" for c in show) + "<th>rerun</th></tr>")
    for _, r in worst.iterrows():
        parts.append("<tr>" + "".join(f"<td>{_fmt(r[c])}</td>" for c in show)
                     + f"<td><code>{html.escape(command(store.dir, r['case_id']))}</code></td></tr>")
    parts.append("</table>")
    style = ("body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}"
             "table{border-collapse:collapse;font-size:small}td,th{border:1px solid #ccc;"
             "padding:2px 6px;text-align:left}img{max-width:100%}figcaption{font-size:small;color:#555}")
    page = out / "report.html"
    page.write_text(f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}"
                    f"</title><style>{style}</style></head><body>\n" + "\n".join(parts)
                    + "\n</body></html>\n")
    return page
