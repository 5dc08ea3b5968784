"""Construct the default vehicle's aerodynamic tables CL, CD, Cm_c/4 (alpha_p, delta_s).

Our own construction, documented here and in the vehicle file:

* Pre-stall: the linear/quadratic model of Toglia & Vendittelli (2010):
  CL = CL0 + CLalpha*alpha + CLds*delta_s,
  CD = CD0 + CD_lines + CDalpha2*alpha^2 + CDds*delta_s,
  Cm = Cm0 + Cmalpha*alpha + Cmds*delta_s.
  CD_lines = 0.05 is added for the suspension lines: the linear model alone then
  peaks at L/D = 3.45 (seed Fig. 2: near 3.5); the stall blend below cuts the
  table's peak to 2.98.
* Post-stall: a low-aspect-ratio flat plate, CN = CN_max sin(alpha) normal to
  the chord, so CL = CN cos(alpha), CD = CD0 + CD_lines + CN sin(alpha) +
  CDds_post*delta_s, and a centre of pressure moving aft of the quarter chord
  as alpha grows: Cm_c/4 = -CN * k_cp * sin(alpha), k_cp = 0.55 (so Cm_c/4 reaches
  -0.97 at 90 deg; the seed's Fig. 2 Cm axis runs to -0.7 at 80 deg). The strong
  nose-down post-stall moment is what makes the zero-brake deep-stall trim vanish at
  mu = 9 deg (the seed's Fig. 3-4 show a single zero-brake branch), so the vehicle
  recovers to the pre-stall glide when a turn ends.
* The two are blended by a logistic function centred on the stall angle
  alpha_stall(delta_s) = alpha_stall0 - dalpha_stall*delta_s with width w, so
  the coefficients are smooth through stall (trim branches and their folds
  can then be continued).

Run `python tools/construct_aero_tables.py` to print the TOML table section.
"""

import math

CONSTRUCTION = {
    "CL0": 0.4, "CLalpha": 2.0, "CLds": 0.21,          # Toglia & Vendittelli 2010
    "CD0": 0.15, "CDalpha2": 1.0, "CDds": 0.3,         # Toglia & Vendittelli 2010
    "Cm0": 0.018, "Cmalpha": -0.2,                      # Toglia & Vendittelli 2010
    "Cmds": 0.0,                                        # our choice: no data
    "CD_lines": 0.05,                                   # our choice: linear L/D peak 3.45 (seed Fig. 2)
    "CN_max": 1.8,                                      # our choice: plate normal force
    "k_cp": 0.55,                                       # our choice: post-stall pitch arm
    "CDds_post": 0.15,                                  # our choice: half the pre-stall brake drag
    "alpha_stall0_deg": 15.0,                           # our choice
    "dalpha_stall_deg": 3.0,                            # our choice: brakes stall earlier
    "width_deg": 2.5,                                   # our choice: stall sharpness
}

ALPHA_DEG = [float(a) for a in range(-20, 81)]
DELTA_S_LEVELS = (0.0, 0.5, 1.0)


def coefficients(alpha_deg: float, delta_s: float, k=CONSTRUCTION):
    """(CL, CD, Cm_c/4) of the construction at one angle of attack and brake."""
    a = math.radians(alpha_deg)
    cl_lin = k["CL0"] + k["CLalpha"] * a + k["CLds"] * delta_s
    cd_lin = k["CD0"] + k["CD_lines"] + k["CDalpha2"] * a * a + k["CDds"] * delta_s
    cm_lin = k["Cm0"] + k["Cmalpha"] * a + k["Cmds"] * delta_s
    cn = k["CN_max"] * math.sin(a)
    cl_fp = cn * math.cos(a)
    cd_fp = k["CD0"] + k["CD_lines"] + cn * math.sin(a) + k["CDds_post"] * delta_s
    cm_fp = -cn * k["k_cp"] * math.sin(a)
    a_stall = k["alpha_stall0_deg"] - k["dalpha_stall_deg"] * delta_s
    x = (alpha_deg - a_stall) / k["width_deg"]
    s = 1.0 / (1.0 + math.exp(-x)) if x > -60 else 0.0
    return ((1 - s) * cl_lin + s * cl_fp,
            (1 - s) * cd_lin + s * cd_fp,
            (1 - s) * cm_lin + s * cm_fp)


def tables(k=CONSTRUCTION):
    """{'CL': [[...] per delta_s level], 'CD': ..., 'Cm': ...} on ALPHA_DEG."""
    out = {"CL": [], "CD": [], "Cm": []}
    for ds in DELTA_S_LEVELS:
        rows = [coefficients(a, ds, k) for a in ALPHA_DEG]
        out["CL"].append([round(r[0], 6) for r in rows])
        out["CD"].append([round(r[1], 6) for r in rows])
        out["Cm"].append([round(r[2], 6) for r in rows])
    return out


def toml_section(k=CONSTRUCTION) -> str:
    t = tables(k)

    def fmt(values):
        lines = []
        for i in range(0, len(values), 10):
            lines.append("    " + ", ".join(f"{v:.6f}".rstrip("0").rstrip(".") if v != 0 else "0.0"
                                            for v in values[i:i + 10]) + ",")
        return "[\n" + "\n".join(lines) + "\n]"

    parts = ["[aero.tables]",
             'source = "our construction: tools/construct_aero_tables.py (Toglia & Vendittelli 2010 '
             'pre-stall, flat-plate post-stall, logistic blend); see its docstring"',
             "alpha_deg = " + fmt(ALPHA_DEG),
             "delta_s = [" + ", ".join(str(d) for d in DELTA_S_LEVELS) + "]"]
    for name in ("CL", "CD", "Cm"):
        for ds, row in zip(("zero", "half", "full"), t[name]):
            parts.append(f"{name}_{ds} = " + fmt(row))
    return "\n".join(parts) + "\n"


if __name__ == "__main__":
    print(toml_section(), end="")
