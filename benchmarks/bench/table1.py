"""The Table 1 part: the paper's Table 1 (first picture, next ones) from the orbit, beside the paper's figures."""
from __future__ import annotations

from .common import mean, median

# The paper's Table 1 (Athlon 1.2 GHz, 512 x 512, seconds; see the shared notes). The paper gives
# RT + RC's next frames only; its first picture is the RT's.
PAPER_TABLE1 = {
    "cornell_box_1": {"rt_first": 46.0, "rt_next": 46.0, "rc_first": None, "rc_next": 13.0,
                      "ilv_first": 47.0, "ilv_next": 4.4},
    "cornell_box_2": {"rt_first": 200.0, "rt_next": 200.0, "rc_first": None, "rc_next": 11.0,
                      "ilv_first": 201.0, "ilv_next": 4.96},
    "sphere_flake_1": {"rt_first": 486.0, "rt_next": 486.0, "rc_first": None, "rc_next": 16.2,
                       "ilv_first": 487.0, "ilv_next": 10.7},
    "sphere_flake_3": {"rt_first": 1229.0, "rt_next": 1229.0, "rc_first": None, "rc_next": 20.3,
                       "ilv_first": 1231.0, "ilv_next": 15.4},
}


def table1_row(name, orbit):
    """One row of Table 1 from a scene's orbit part: first / next seconds, errors, ratios beside the paper's."""
    c = orbit["curves"]
    row = {"scene": name, "resolution": orbit["resolution"], "frames": orbit["frames"], "degrees": orbit["degrees"],
           "fraction": orbit["fraction"]}
    for m in ("rt", "rc", "ilv", "cycles_1spp", "cycles_1spp_oidn"):
        if m not in c:
            continue
        pts = c[m]
        row[m] = {"first_s": pts[0]["ms"] / 1000, "next_s": median([p["ms"] for p in pts[1:]]) / 1000
                  if len(pts) > 1 else None,
                  "relmse_first": pts[0].get("relmse"),
                  "relmse_next": mean([p.get("relmse") for p in pts[1:]]),
                  "flip_first": pts[0].get("flip"), "flip_next": mean([p.get("flip") for p in pts[1:]])}
    nxt = {m: row[m]["next_s"] for m in ("rt", "rc", "ilv") if m in row}
    row["ratios"] = {"rt_over_ilv_next": nxt["rt"] / nxt["ilv"], "rc_over_ilv_next": nxt["rc"] / nxt["ilv"],
                     "rt_over_ilv_first": row["rt"]["first_s"] / row["ilv"]["first_s"]}
    if "cycles_1spp" in row:
        row["ratios"]["ilv_next_over_cycles_1spp"] = nxt["ilv"] / row["cycles_1spp"]["next_s"]
    paper = PAPER_TABLE1.get(name)
    if paper:
        row["paper"] = dict(paper, rt_over_ilv_next=paper["rt_next"] / paper["ilv_next"],
                            rc_over_ilv_next=paper["rc_next"] / paper["ilv_next"],
                            rt_over_ilv_first=paper["rt_first"] / paper["ilv_first"],
                            resolution=[512, 512], machine="Athlon 1.2 GHz")
    row["error_note"] = ("relmse_next / flip_next: mean over the orbit's reference frames after the first "
                         "(relMSE eps 0.01, HDR-FLIP)")
    return row
