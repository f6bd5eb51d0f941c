"""The bench's markdown summary (printed, written to summary.md, stored in bench.json, pasted into the README)."""
from __future__ import annotations

import json

from .common import reference_frames

def _f(v, fmt="{:.4f}"):
    return "-" if v is None else fmt.format(v)


def _t(seconds):
    if seconds is None:
        return "-"
    if seconds >= 60:
        return f"{seconds / 60:.1f} min"
    if seconds >= 1:
        return f"{seconds:.2f} s"
    return f"{1000 * seconds:.0f} ms"


def summary_markdown(data):
    """The markdown summary of a bench result (what the README can paste)."""
    s = data["settings"]
    lines = [f"Benchmark `python -m benchmarks.bench{' --quick' if data['mode'] == 'quick' else ''}` "
             f"({data['mode']} mode, {data['machine']['cpus']} cores, {_t(data['seconds'])} in all). "
             "relMSE with eps 0.01 and HDR-FLIP against Cycles CPU references (no denoising, no adaptive sampling); "
             "OpenImageDenoise: " + ("available" if data["oidn"].get("available") else
                                     f"not available ({data['oidn'].get('error', 'no change')})") + "."]
    if data.get("partial"):
        lines[0] += " **Partial**: the run had not finished when this was written."
    scenes = data["scenes"]
    if any("f12" in v for v in scenes.values()):
        f = s["f12"]
        lines += ["", f"F12, {f['resolution']} x {f['resolution']}, reference Cycles {f['reference_samples']} spp; "
                  f"RT {f['rt']['common']['pixel_samples']} spp at M x N cells; Cycles N spp (+ OIDN):", "",
                  "| scene | method | settings | seconds | relMSE | HDR-FLIP |", "|---|---|---|---|---|---|"]
        for name, v in scenes.items():
            if "f12" not in v:
                continue
            c = v["f12"]["curves"]
            for m in ("rt", "ilv"):
                for p in c[m]:
                    lines.append(f"| {name} | {m} | {p['label']} | {_t(p['seconds'])} | {_f(p['relmse'])} | "
                                 f"{_f(p.get('flip'), '{:.3f}')} |")
            den = {p["samples"]: p for p in c.get("cycles_oidn", [])}
            for p in c["cycles"]:
                d = den.get(p["samples"])
                if d:
                    lines.append(f"| {name} | cycles | {p['label']} (+ OIDN) | {_t(p['seconds'])} "
                                 f"({_t(d['seconds'])}) | "
                                 f"{_f(p['relmse'])} ({_f(d['relmse'])}) | {_f(p.get('flip'), '{:.3f}')} "
                                 f"({_f(d.get('flip'), '{:.3f}')}) |")
                else:
                    lines.append(f"| {name} | cycles | {p['label']} | {_t(p['seconds'])} | {_f(p['relmse'])} | "
                                 f"{_f(p.get('flip'), '{:.3f}')} |")
    if data.get("table1"):
        o = s["orbit"]
        lines += ["", f"Table 1 on this machine: orbits of {o['degrees']} degrees in {o['frames']} frames, "
                  f"{o['resolution']} x {o['resolution']}, {100 * o['fraction']:.0f} % of the pixels a frame; "
                  f"first picture / next ones (median); error = mean relMSE over the next frames' reference views "
                  f"(frames {', '.join(map(str, reference_frames(o['frames'], o['reference_every'])))}: "
                  f"every {o['reference_every']} frames and the last; Cycles {o['reference_samples']} spp). "
                  "Paper: Athlon 1.2 GHz, 512 x 512.", "",
                  "| scene | RT | RT + RC | RC + 5D ILV | Cycles 1 spp / frame | RT / ILV next (paper) | "
                  "RC / ILV next (paper) | relMSE RT / RC / ILV / Cycles 1 spp |", "|---|---|---|---|---|---|---|---|"]
        for r in data["table1"]:
            p = r.get("paper", {})
            cyc = r.get("cycles_1spp", {})
            lines.append(
                f"| {r['scene']} | {_t(r['rt']['first_s'])} / {_t(r['rt']['next_s'])} | "
                f"{_t(r['rc']['first_s'])} / {_t(r['rc']['next_s'])} | {_t(r['ilv']['first_s'])} / "
                f"{_t(r['ilv']['next_s'])} | {_t(cyc.get('next_s'))} | {r['ratios']['rt_over_ilv_next']:.1f}x "
                f"({_f(p.get('rt_over_ilv_next'), '{:.1f}x')}) | {r['ratios']['rc_over_ilv_next']:.2f}x "
                f"({_f(p.get('rc_over_ilv_next'), '{:.2f}x')}) | {_f(r['rt']['relmse_next'], '{:.3f}')} / "
                f"{_f(r['rc']['relmse_next'], '{:.3f}')} / {_f(r['ilv']['relmse_next'], '{:.3f}')} / "
                f"{_f(cyc.get('relmse_next'), '{:.3f}')} |")
    sc = data.get("scaling")
    if sc:
        sset = sc["resolution"].get("settings")
        sset = sset if isinstance(sset, str) else "settings " + json.dumps(sset)
        lines += ["", f"Scaling (frame times of the viewport session, {sset}; "
                  f"first picture / next ones, {100 * sc['resolution']['fraction']:.0f} % of the pixels a frame; "
                  f"memory: {sc['memory_method']}):", "",
                  "| axis | value | RT frame | RC first / next | ILV first / next | ILV records | "
                  "peak RSS RT / RC / ILV (MiB) | growth RT / RC / ILV (MiB) |", "|---|---|---|---|---|---|---|---|"]
        for part, key in (("resolution", "resolution"), ("triangles", "triangles")):
            by = {}
            for p in sc[part]["points"]:
                by.setdefault(p[key], {})[p["method"]] = p
            for x, m in by.items():
                def g(method, field, scale=1.0, fmt=None):
                    v = m.get(method, {}).get(field)
                    return "-" if v is None else (fmt.format(v) if fmt else _t(v * scale))
                any_row = next(iter(m.values()))
                extra = f" (level {any_row['level']})" if part == "triangles" else f" x {x}"
                lines.append(
                    f"| {part} | {x}{extra} | {g('rt', 'first_ms', 1e-3)} | {g('rc', 'first_ms', 1e-3)} / "
                    f"{g('rc', 'next_ms', 1e-3)} | {g('ilv', 'first_ms', 1e-3)} / {g('ilv', 'next_ms', 1e-3)} | "
                    f"{g('ilv', 'records', fmt='{}')} | " + " / ".join(g(k, "peak_rss_mb", fmt="{:.0f}") for k in
                                                                       ("rt", "rc", "ilv"))
                    + " | " + " / ".join(g(k, "growth_mb", fmt="{:.0f}") for k in ("rt", "rc", "ilv")) + " |")
        lines += ["", f"ILV lookup against records ({sc['records']['queries']} queries in one batch):", "",
                  "| material | records | directions | us / query | insert s | peak RSS (MiB) | growth (MiB) |",
                  "|---|---|---|---|---|---|---|"]
        for p in sc["records"]["points"]:
            lines.append(f"| {p['kind']} | {p['records']} | {p['directions']} | {p['us_per_query']:.2f} | "
                         f"{p['insert_seconds']:.2f} | {p['peak_rss_mb']:.0f} | {p['growth_mb']:.0f} |")
        tx = sc.get("textures")
        if tx:
            by = {}
            for p in tx["points"]:
                by.setdefault((p["data"], p.get("access", "random")), {})[p["interpolation"]] = p["ns_per_lookup"]
            lines += ["", f"Texture lookups ({tx['lookups']} uv on a {tx['size']} x {tx['size']} image, ns per "
                      f"lookup, one thread; target Linear <= {tx['target_ns_linear']} ns):", "",
                      "| data | access | Closest | Linear | Cubic |", "|---|---|---|---|---|"]
            for (data_kind, access), m in by.items():
                lines.append(f"| {data_kind} | {access} | "
                             + " | ".join(_f(m.get(k), "{:.0f}") for k in ("Closest", "Linear", "Cubic")) + " |")
        cc = sc.get("caustics")
        if cc:
            lines += ["", f"The caustic cache against photons ({cc['scene']}; one pass, then estimates at 100,000 "
                      "stored photons):", "",
                      "| photons shot | stored | build s | cache MB | radius | us / estimate | growth (MiB) |",
                      "|---|---|---|---|---|---|---|"]
            for p in cc["points"]:
                lines.append(f"| {p['photons_shot']} | {p['photons_stored']} | {p['build_seconds']:.2f} | "
                             f"{p['cache_mb']:.0f} | {p['radius']:.4f} | {p['estimate_us_per_point']:.1f} | "
                             f"{p['growth_mb']:.0f} |")
    return "\n".join(lines) + "\n"


def stability_markdown(data):
    """The stability part's tables ("" when it did not run): one row per case, then the mitigations."""
    st = data.get("stability")
    if not st or not st.get("cases"):
        return ""
    s, cases = st["settings"], st["cases"]
    f3 = "{:.3f}"

    def f12(c, m, key, fmt=f3):
        return _f(c["f12"]["methods"].get(m, {}).get(key), fmt)

    def orb(c, m, key, fmt=f3):
        return _f(c["orbit"]["methods"].get(m, {}).get(key), fmt)

    cyc = "cycles_1spp_oidn" if data["oidn"].get("available") else "cycles_1spp"
    lines = ["", f"Stability (`--parts stability`): F12 {s['f12_resolution']} px against Cycles "
             f"{s['f12_reference_samples']} spp; rt and ilv at the defaults, rt and Cycles at the ilv's time "
             "(Cycles + OIDN where available in parentheses). Blotch = share of the ILV's luminance error energy "
             "that a 3 px blur keeps (noise ~0.01, a blotch ~1; target <= 0.5); worst 1 % = mean relMSE of the worst "
             f"1 % of pixels. Orbit {s['orbit_resolution']} px (the case's motion, Cycles "
             f"{s['orbit_reference_samples']} spp a view): mean relMSE and flicker ratio (temporal flicker over the "
             f"reference orbit's own, target <= 1.5) of rc / ilv / {cyc.replace('_', ' ')}.", "",
             "| case | failure | F12 FLIP rt / ilv / rt eq. time / Cycles eq. time | ILV blotch | ILV worst 1 % | "
             "orbit relMSE rc / ilv / Cycles | flicker ratio rc / ilv / Cycles | records F12 / orbit |",
             "|---|---|---|---|---|---|---|---|"]
    for name, c in cases.items():
        cyc_f12 = f12(c, "cycles_equal_time", "flip")
        if "cycles_equal_time_oidn" in c["f12"]["methods"]:
            cyc_f12 += f" ({f12(c, 'cycles_equal_time_oidn', 'flip')})"
        lines.append(
            f"| {name.removeprefix('stress_')} | {c['failure'] or '-'} | {f12(c, 'rt', 'flip')} / "
            f"{f12(c, 'ilv', 'flip')} / {f12(c, 'rt_equal_time', 'flip')} / {cyc_f12} | "
            f"{f12(c, 'ilv', 'blotch', '{:.2f}')} | {f12(c, 'ilv', 'worst_1pct')} | "
            + " / ".join(orb(c, m, "relmse_mean", "{:.4f}") for m in ("rc", "ilv", cyc))
            + " | " + " / ".join(orb(c, m, "flicker_ratio", "{:.2f}") for m in ("rc", "ilv", cyc))
            + f" | {f12(c, 'ilv', 'records', '{}')} / {orb(c, 'ilv', 'records', '{}')} |")
    lines += ["", "Mitigations, each toggled against the defaults (on where the default is off): the ilv's figures "
              "default -> toggled (F12 only for the ILV records' own; the held view's relMSE = the last of "
              f"{s.get('hold_frames', 0)} still frames after the motion):", "",
              "| case | mitigation | F12 FLIP | F12 blotch | F12 seconds | orbit relMSE | flicker ratio | "
              "held view relMSE | orbit ms (median) | records |", "|---|---|---|---|---|---|---|---|---|---|"]
    for name, c in cases.items():
        base_f, base_o = c["f12"]["methods"]["ilv"], c["orbit"]["methods"]["ilv"]
        for m, v in c["mitigations"].items():
            f, o = v["f12"] or {}, v["orbit"]

            def pair(a, b, key, fmt=f3):
                return f"{_f(a.get(key), fmt)} -> {_f(b.get(key), fmt)}" if b else "-"

            lines.append(
                f"| {name.removeprefix('stress_')} | {m} {v['state']} | {pair(base_f, f, 'flip')} | "
                f"{pair(base_f, f, 'blotch', '{:.2f}')} | {pair(base_f, f, 'seconds', '{:.2f}')} | "
                f"{pair(base_o, o, 'relmse_mean', '{:.4f}')} | {pair(base_o, o, 'flicker_ratio', '{:.2f}')} | "
                f"{pair(base_o.get('hold', {}), o.get('hold'), 'relmse_last', '{:.4f}')} | "
                f"{pair(base_o, o, 'ms_median_next', '{:.0f}')} | {pair(base_o, o, 'records', '{}')} |")
    return "\n".join(lines) + "\n"


def _at_ilv_ms(v):
    """The "at the ILV's ms" cells of a budget's row: the better Cycles at the ILV's frame time, the ratios."""
    a = v.get("at_ilv_ms")
    if not a or not a.get("cycles_best"):
        return "- | -"
    c, r = a[a["cycles_best"]], a.get("ratios", {})
    name = "+ OIDN" if a["cycles_best"] == "cycles_oidn" else "plain"
    return (f"{name} /{c['divider']} at {a['budget_ms']:.0f} ms: {_f(c.get('relmse_mean'), '{:.4f}')} / "
            f"{_f(c.get('flip_mean'), '{:.3f}')} | {_f(r.get('relmse_mean'), '{:.2f}')} / "
            f"{_f(r.get('flip_mean'), '{:.2f}')}")


def viewport_markdown(data):
    """The viewport part's tables ("" when it did not run): per scene, resolution and budget the orbit's mean
    errors beside Cycles at that budget, then the time to relMSE 0.01 / 0.003 after the stop, then memory."""
    vp = data.get("viewport")
    if not vp or not vp.get("scenes"):
        return ""
    s = vp["settings"]
    f3, f4 = "{:.3f}", "{:.4f}"

    def cyc(v, key, field, fmt):
        c = v.get(key)
        if not c:
            return "-"
        if not c.get("frames"):
            return f"does not fit ({_f(c['render_ms'], '{:.0f}')} ms at /{c['divider']})"
        return _f(c.get(field), fmt) + ("" if c["fits"] else " (over budget)")

    lines = ["", f"Viewport at equal frame time (`--parts viewport`): orbits of {s['degrees']} degrees in "
             f"{s['orbit_frames']} frames (the first {s['frames']} run), through the viewport session (frame budget, "
             "progressive); errors every "
             f"{s['reference_every']} frames and at the last against Cycles {s['reference_samples']} spp of each view. "
             "Cycles: 1 sample at the resolution divider whose render (less a bpy call's fixed cost) fits the "
             "budget, upscaled bilinearly; + OIDN where the denoised render fits. Ratio = ILV / the better Cycles "
             "(targets: relMSE <= 0.5, FLIP < 1). Where the ILV's frames (median after the first) took longer than "
             "the budget, the last columns give the better Cycles at that time and the ratio to it.", "",
             "| scene | size | budget | ILV ms (median) | ILV relMSE / FLIP | Cycles /div (render ms) | "
             "Cycles relMSE / FLIP | + OIDN /div | + OIDN relMSE / FLIP | ratio relMSE / FLIP | "
             "at the ILV's ms: Cycles relMSE / FLIP | ratio |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, e in vp["scenes"].items():
        for key, run in e["runs"].items():
            for b, v in run["budgets"].items():
                il, r = v["ilv"], v.get("ratios", {})
                c, d = v.get("cycles", {}), v.get("cycles_oidn")
                lines.append(
                    f"| {name} | {key} | {b} ms | {il['ms_median']:.0f} | {_f(il['relmse_mean'], f4)} / "
                    f"{_f(il['flip_mean'], f3)} | /{c.get('divider', '-')} ({_f(c.get('render_ms'), '{:.0f}')}) | "
                    f"{cyc(v, 'cycles', 'relmse_mean', f4)} / {cyc(v, 'cycles', 'flip_mean', f3)} | "
                    + (f"/{d['divider']} ({_f(d['render_ms'], '{:.0f}')})" if d else "-") + " | "
                    + (f"{cyc(v, 'cycles_oidn', 'relmse_mean', f4)} / {cyc(v, 'cycles_oidn', 'flip_mean', f3)}"
                       if d and d.get("frames") else cyc(v, "cycles_oidn", "relmse_mean", f4)) + " | "
                    f"{_f(r.get('relmse_mean'), '{:.2f}')} / {_f(r.get('flip_mean'), '{:.2f}')} | "
                    + _at_ilv_ms(v) + " |")
    lines += ["", f"After the camera stops ({s['still_s']:g} s; the ILV refining the last view at each budget, "
              "denoised as the viewport does it, its clock counting steps and denoising; Cycles' progressive render "
              "at 1, 2, 4 ... samples, each a whole timed render), against Cycles "
              f"{s.get('still_reference_samples') or s['reference_samples']} spp of that view: time to relMSE 0.01 / "
              "0.003 (- : not within the time). Target: ILV's time to 0.003 <= 0.5 x Cycles + OIDN's.", "",
              "| scene | size | budget | ILV | ILV + OIDN | Cycles | Cycles + OIDN | ILV / Cycles + OIDN (0.003) | "
              "ILV relMSE at the end |", "|---|---|---|---|---|---|---|---|---|"]
    for name, e in vp["scenes"].items():
        for key, run in e["runs"].items():
            ct = run["still_cycles"]["time_to"]

            def both(tt):
                return f"{_t(tt['0.01'])} / {_t(tt['0.003'])}" if tt else "-"

            for b, v in run["budgets"].items():
                st = v["still"]
                end = st["ilv"][-1]["relmse"] if st["ilv"] else None
                lines.append(f"| {name} | {key} | {b} ms | {both(st['time_to']['ilv'])} | "
                             f"{both(st['time_to']['ilv_oidn']) if st['ilv_oidn'] else '-'} | "
                             f"{both(ct.get('cycles'))} | {both(ct.get('cycles_oidn'))} | "
                             f"{_f(st.get('time_to_0.003_over_cycles_oidn'), '{:.2f}')} | {_f(end, f4)} |")
        note = e["denoiser"]["message"]
        if note:
            lines.append(f"\nILV + OIDN not run for {name}: {note}")
    m = vp.get("memory")
    if m:
        lines.append("")
        if "error" in m:
            lines.append(f"Viewport memory: the measurement failed ({m['error']}).")
        else:
            lines.append(f"Viewport memory ({m['scene']}, {m['resolution'][0]} x {m['resolution'][1]}, "
                         f"{m['budget_ms']} ms budget, {m['frames']} orbit + {m['still_frames']} still frames, {m['records']} records): "
                         f"the session's peak RSS growth over the exported scene {m['growth_mb']:.0f} MiB (target <= "
                         f"{m['target_growth_mb']} MB), {m['rss_held_mb'] - m['rss_before_mb']:.0f} MiB held at the "
                         f"end; the engine's code (numba and its kernels, loaded once a process) "
                         f"{m['engine_code_mb']:.0f} MiB more; {m['method']}.")
    return "\n".join(lines) + "\n"
