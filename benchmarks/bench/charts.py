"""The bench's charts (matplotlib, a development dependency imported only when the charts are drawn)."""
from __future__ import annotations

import os

import numpy as np

STYLE = {"rt": ("tab:blue", "o"), "rc": ("tab:orange", "s"), "ilv": ("tab:green", "^"),
         "cycles": ("tab:gray", "x"), "cycles_oidn": ("tab:purple", "D"),
         "cycles_1spp": ("tab:gray", "x"), "cycles_1spp_oidn": ("tab:purple", "D"),
         "diffuse": ("tab:brown", "o"), "glossy": ("tab:pink", "s"),
         "rt_equal_time": ("tab:cyan", "o"), "cycles_equal_time": ("tab:gray", "x"),
         "cycles_equal_time_oidn": ("tab:purple", "D")}


def _plt():
    import matplotlib  # noqa: PLC0415  (development dependency: only the benchmark draws)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    return plt


def _save(fig, out, stem):
    paths = []
    for ext in ("png", "svg"):
        p = os.path.join(out, f"{stem}.{ext}")
        fig.savefig(p, dpi=110, bbox_inches="tight")
        paths.append(p)
    return paths


def _pos(v):
    return v is not None and np.isfinite(v) and v > 0


def chart_f12(name, f12, out):
    """Error against wall time, relMSE and HDR-FLIP side by side: f12_<scene>.png / .svg."""
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), layout="constrained")
    for ax, metric, title in ((axes[0], "relmse", "relMSE (eps 0.01)"), (axes[1], "flip", "HDR-FLIP")):
        for curve, pts in f12["curves"].items():
            xy = [(p["seconds"], p[metric], p["label"]) for p in pts if _pos(p.get(metric)) and _pos(p["seconds"])]
            if not xy:
                continue
            c, mk = STYLE.get(curve, ("k", "o"))
            ax.plot([a for a, _, _ in xy], [b for _, b, _ in xy], marker=mk, color=c, label=curve)
            for a, b, lab in xy:
                ax.annotate(lab.replace(" + OIDN", ""), (a, b), fontsize=6, xytext=(3, 3), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    r = f12["resolution"]
    fig.suptitle(f"{name} F12 {r[0]}x{r[1]}: error vs time (reference Cycles {f12['reference']['samples']} spp)")
    paths = _save(fig, out, f"f12_{name}")
    plt.close(fig)
    return paths


def chart_orbit(name, orbit, out):
    """Per-frame milliseconds, relMSE and HDR-FLIP along the orbit: orbit_<scene>.png / .svg."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.6), layout="constrained")
    for curve, pts in orbit["curves"].items():
        c, mk = STYLE.get(curve, ("k", "o"))
        axes[0].plot([p["frame"] for p in pts], [p["ms"] for p in pts], marker=mk, ms=3, color=c, label=curve)
        for ax, metric in ((axes[1], "relmse"), (axes[2], "flip")):
            xy = [(p["frame"], p[metric]) for p in pts if _pos(p.get(metric))]
            if xy:
                ax.plot([a for a, _ in xy], [b for _, b in xy], marker=mk, color=c, label=curve)
    for ax, lab in zip(axes, ("ms per frame", "relMSE (eps 0.01) vs Cycles view reference", "HDR-FLIP")):
        ax.set_yscale("log")
        ax.set_xlabel("frame")
        ax.set_ylabel(lab)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    r = orbit["resolution"]
    fig.suptitle(f"{name} orbit {r[0]}x{r[1]}, {orbit['degrees']} degrees in {orbit['frames']} frames "
                 f"(errors at frames {orbit['reference']['frames']})")
    paths = _save(fig, out, f"orbit_{name}")
    plt.close(fig)
    return paths


def chart_scaling(sc, out):
    """Frame time and memory growth against pixels, triangles and records: scaling.png / .svg."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(16, 9), layout="constrained")
    for col, part, xkey, xlabel in ((0, "resolution", "pixels", "pixels"), (1, "triangles", "triangles", "triangles")):
        pts = sc[part]["points"]
        for method in ("rt", "rc", "ilv"):
            sel = [p for p in pts if p["method"] == method]
            if not sel:
                continue
            c, mk = STYLE[method]
            axes[0, col].plot([p[xkey] for p in sel], [p["next_ms"] for p in sel], marker=mk, color=c,
                              label=f"{method} next frame" if method != "rt" else "rt frame")
            if method != "rt":  # RT frames all cost the same: one is measured
                axes[0, col].plot([p[xkey] for p in sel], [p["first_ms"] for p in sel], marker=mk, color=c, ls=":",
                                  label=f"{method} first frame")
            axes[1, col].plot([p[xkey] for p in sel], [p["growth_mb"] for p in sel], marker=mk, color=c,
                              label=method)
        axes[0, col].set_ylabel("ms per frame")
        axes[0, col].set_title(f"frame time vs {part}")
        axes[1, col].set_ylabel("peak RSS growth (MiB)")
        for ax in (axes[0, col], axes[1, col]):
            ax.set_xscale("log")
            ax.set_xlabel(xlabel)
    rp = sc["records"]["points"]
    for kind in ("diffuse", "glossy"):
        sel = [p for p in rp if p["kind"] == kind]
        if not sel:
            continue
        c, mk = STYLE[kind]
        lab = kind + (f" ({sel[0]['directions']} directions)" if kind == "glossy" else "")
        axes[0, 2].plot([p["records"] for p in sel], [p["us_per_query"] for p in sel], marker=mk, color=c, label=lab)
        axes[1, 2].plot([p["records"] for p in sel], [p["growth_mb"] for p in sel], marker=mk, color=c, label=lab)
    axes[0, 2].set_ylabel("us per query")
    axes[0, 2].set_title("ILV lookup vs records")
    axes[1, 2].set_ylabel("peak RSS growth (MiB)")
    for ax in (axes[0, 2], axes[1, 2]):
        ax.set_xscale("log")
        ax.set_xlabel("records")
    for ax in axes[0]:
        ax.set_yscale("log")
    for ax in axes.ravel():
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"scaling (memory: {sc['memory_method'].split(' (')[0]})")
    paths = _save(fig, out, "scaling")
    plt.close(fig)
    return paths


# the stability part's methods, in the order of its charts and table
STABILITY_F12 = ("rt", "ilv", "rt_equal_time", "cycles_equal_time", "cycles_equal_time_oidn")
STABILITY_ORBIT = ("rt", "rc", "ilv", "cycles_1spp", "cycles_1spp_oidn")


def _bars(ax, labels, series, title, log=False, target=None):
    """Grouped bars, one group per label: ``series`` = [(name, value per label)] (None: left out)."""
    width = 0.8 / max(len(series), 1)
    for i, (name, values) in enumerate(series):
        xy = [(j + (i - (len(series) - 1) / 2) * width, v) for j, v in enumerate(values) if _pos(v)]
        if xy:
            ax.bar([x for x, _ in xy], [v for _, v in xy], width, color=STYLE.get(name, (None,))[0], label=name)
    if target is not None:
        ax.axhline(target, color="red", ls="--", lw=1, label=f"target {target}")
    ax.set_xticks(range(len(labels)))
    ax.set_xticklabels(labels, rotation=35, ha="right", fontsize=7)
    ax.set_title(title, fontsize=9)
    if log:
        ax.set_yscale("log")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=6)


def _ratio(a, b):
    return a / b if _pos(a) and _pos(b) else None


def chart_stability(stab, out):
    """The stability part: per stress case the F12 HDR-FLIP, blotch share and worst 1 % per method, the
    orbit's flicker ratio and mean relMSE per method, and per mitigation (toggled against the defaults)
    the change of the ILV's F12 FLIP, orbit flicker ratio and orbit relMSE: stability.png / .svg."""
    plt = _plt()
    cases = stab["cases"]
    names = list(cases)
    labels = [n.removeprefix("stress_") for n in names]
    fig, axes = plt.subplots(2, 4, figsize=(22, 9), layout="constrained")

    def per_method(part, methods, key):
        present = [m for m in methods if any(m in cases[n][part]["methods"] for n in names)]
        return [(m, [cases[n][part]["methods"].get(m, {}).get(key) for n in names]) for m in present]

    _bars(axes[0, 0], labels, per_method("f12", STABILITY_F12, "flip"), "F12 HDR-FLIP")
    _bars(axes[0, 1], labels, per_method("f12", STABILITY_F12, "blotch"), "F12 blotch share (3 px blur)", target=0.5)
    _bars(axes[0, 2], labels, per_method("f12", STABILITY_F12, "worst_1pct"), "F12 relMSE of the worst 1 %", log=True)
    _bars(axes[1, 0], labels, per_method("orbit", STABILITY_ORBIT, "flicker_ratio"),
          "orbit flicker / the reference orbit's", log=True, target=1.5)
    _bars(axes[1, 1], labels, per_method("orbit", STABILITY_ORBIT, "relmse_mean"), "orbit mean relMSE", log=True)
    mits = list(stab["settings"]["mitigations"])
    first = cases[names[0]]["mitigations"]
    mit_labels = [f"{m} {first[m]['state']}" for m in mits]

    def deltas(part, key):  # per case: the toggled run's figure over the default ilv's
        return [(lab, [_ratio((cases[n]["mitigations"][m][part] or {}).get(key),
                              cases[n][part]["methods"]["ilv"].get(key)) for m in mits])
                for n, lab in zip(names, labels)]

    _bars(axes[0, 3], mit_labels, deltas("f12", "flip"), "mitigation: ilv F12 FLIP toggled / default", log=True,
          target=1.0)
    _bars(axes[1, 2], mit_labels, deltas("orbit", "flicker_ratio"), "mitigation: ilv orbit flicker toggled / default",
          log=True, target=1.0)
    _bars(axes[1, 3], mit_labels, deltas("orbit", "relmse_mean"), "mitigation: ilv orbit relMSE toggled / default",
          log=True, target=1.0)
    s = stab["settings"]
    fig.suptitle(f"stability: F12 {s['f12_resolution']} px (Cycles {s['f12_reference_samples']} spp reference), "
                 f"orbit {s['orbit_resolution']} px (Cycles {s['orbit_reference_samples']} spp a view)")
    paths = _save(fig, out, "stability")
    plt.close(fig)
    return paths


# the viewport part's curves: the ILV, Cycles at the budget's divider (+ OIDN), and after the stop
VIEWPORT_STYLE = {"ilv": ("tab:green", "^", "-"), "ilv_oidn": ("tab:olive", "v", "-"),
                  "cycles": ("tab:gray", "x", "--"), "cycles_oidn": ("tab:purple", "D", "--")}
VIEWPORT_LABEL = {"ilv": "ILV", "ilv_oidn": "ILV + OIDN", "cycles": "Cycles", "cycles_oidn": "Cycles + OIDN"}


def _viewport_curve(ax, pts, x, y, curve, label):
    xy = [(p[x], p[y]) for p in pts if _pos(p.get(y)) and (x == "frame" or _pos(p.get(x)))]
    if xy:
        c, mk, ls = VIEWPORT_STYLE[curve]
        ax.plot([a for a, _ in xy], [b for _, b in xy], marker=mk, ms=4, color=c, ls=ls, label=label)


def chart_viewport(name, entry, out):
    """The viewport part, a figure per resolution (viewport_<scene>_<W>x<H>.png / .svg): per budget the per-frame
    relMSE and HDR-FLIP of the ILV beside Cycles at that budget (its divider, + OIDN where it fits), then the
    error against wall time after the camera stops (every budget's ILV, ILV + OIDN, Cycles' progressive render
    +- OIDN), the thresholds 0.01 and 0.003 dashed."""
    plt = _plt()
    paths = []
    for key, run in entry["runs"].items():
        budgets = run["budgets"]
        fig, axes = plt.subplots(2, len(budgets) + 1, figsize=(5 * (len(budgets) + 1), 8.5), layout="constrained",
                                 squeeze=False)
        for col, (b, v) in enumerate(budgets.items()):
            for row, metric in enumerate(("relmse", "flip")):
                ax = axes[row, col]
                _viewport_curve(ax, v["ilv"]["frames"], "frame", metric, "ilv",
                                f"ILV ({v['ilv']['ms_median']:.0f} ms median)")
                for curve in ("cycles", "cycles_oidn"):
                    c = v.get(curve)
                    if c and c.get("frames"):
                        _viewport_curve(ax, c["frames"], "frame", metric, curve,
                                        f"{VIEWPORT_LABEL[curve]} 1 spp /{c['divider']}"
                                        + ("" if c["fits"] else " (does not fit)"))
                ax.set_yscale("log")
                ax.set_xlabel("frame")
                ax.set_ylabel("relMSE (eps 0.01)" if metric == "relmse" else "HDR-FLIP")
                ax.set_title(f"budget {b} ms", fontsize=9)
                ax.grid(True, which="both", alpha=0.3)
                ax.legend(fontsize=7)
        for row, metric in enumerate(("relmse", "flip")):
            ax = axes[row, -1]
            for b, v in budgets.items():
                for curve in ("ilv", "ilv_oidn"):
                    _viewport_curve(ax, v["still"][curve], "seconds", metric, curve,
                                    f"{VIEWPORT_LABEL[curve]} {b} ms")
            for curve in ("cycles", "cycles_oidn"):
                if curve in run["still_cycles"]:
                    _viewport_curve(ax, run["still_cycles"][curve], "seconds", metric, curve,
                                    f"{VIEWPORT_LABEL[curve]} progressive")
            if metric == "relmse":
                for thr in (0.01, 0.003):
                    ax.axhline(thr, color="red", ls=":", lw=1)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("seconds after the camera stops")
            ax.set_ylabel("relMSE (eps 0.01)" if metric == "relmse" else "HDR-FLIP")
            still = run["reference"].get("still") or {}
            ax.set_title(f"after the stop (against Cycles {still.get('samples', run['reference']['samples'])} spp)",
                         fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        w, h = run["resolution"]
        fig.suptitle(f"{name} viewport {w}x{h}: {run['orbit']}, against Cycles {run['reference']['samples']} spp "
                     f"of each view (frames {run['reference']['frames']})")
        paths += _save(fig, out, f"viewport_{name}_{key}")
        plt.close(fig)
    return paths
