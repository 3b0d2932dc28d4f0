# Bonded-sphere crush of one grain in YADE (the peer of `grainbreak crush`, see README.md).
#
#   SPHERES=spheres.csv OUT_JSON=yade.json yade -j1 -n -x bench/dem/yade_crush.py
#
# SPHERES: CSV x_m,y_m,z_m,r_m (from crates/dem/examples/export_spheres.rs: one ball per Voronoi
# cell of grainbreak's block model, at the cell's centroid with the cell's volume, in the posed
# frame: loading along z). Law: JCFpm (Law2_ScGeom_JCFpmPhys_JointedCohesiveFrictionalPM), bonds
# on every sphere pair closer than INTR x the sum of radii at the start, Table 1 mapped as
# young = E* = 1.9 GPa, poisson (= ks/kn in JCFpm) = 1/2.5, tensile strength 29 MPa, cohesion
# 28.5 MPa, friction 0.5 (atan 0.5); walls young 1.9 GPa, ks/kn = 1, no cohesion. Two walls
# approach at PLATEN_V each (default 0.04 m/s) after the same half-cosine ramp as grainbreak
# (2e-4 s), local damping 0.5, time step from GlobalStiffnessTimeStepper with safety 0.5 (the
# stiffness-based scheme grainbreak also uses; YADE needs 0.5 here, see SAFETY). Stop rule as grainbreak's: once 2 % of the
# bonds have broken and the platen force has fallen below 0.3 x the peak after the peak, go on
# for a further 1 % of the initial gap; or at 50 % closure.
import json
import math
import os
import time

import yade
from yade import utils

spheres_csv = os.environ["SPHERES"]
out_json = os.environ["OUT_JSON"]
V = float(os.environ.get("PLATEN_V", "0.04"))
RAMP = 2e-4
INTR = float(os.environ.get("INTR", "1.0"))
MAX_ITER = int(os.environ.get("MAX_ITER", "5000000"))
E, KAPPA, ST, COH, MU, RHO = 1.9e9, 2.5, 29e6, 28.5e6, 0.5, 2650.0
EVERY = 50
# 0.8 (grainbreak's safety) blew this packing up within 200 steps; 0.5 is stable.
SAFETY = float(os.environ.get("DT_SAFETY", "0.5"))

balls = []
with open(spheres_csv) as f:
    next(f)
    for line in f:
        x, y, z, r = (float(s) for s in line.split(","))
        balls.append(((x, y, z), r))

mat = O.materials.append(JCFpmMat(young=E, poisson=1.0 / KAPPA, frictionAngle=math.atan(MU),
                                  density=RHO, tensileStrength=ST, cohesion=COH, type=1))
wmat = O.materials.append(JCFpmMat(young=E, poisson=1.0, frictionAngle=math.atan(MU),
                                   density=RHO, tensileStrength=0.0, cohesion=0.0, type=2))
for c, r in balls:
    O.bodies.append(utils.sphere(c, r, material=mat))
z_top = max(c[2] + r for c, r in balls)
z_bot = min(c[2] - r for c, r in balls)
top = O.bodies.append(utils.wall(z_top, axis=2, sense=-1, material=wmat))
bot = O.bodies.append(utils.wall(z_bot, axis=2, sense=1, material=wmat))
gap0 = z_top - z_bot

O.engines = [
    ForceResetter(),
    InsertionSortCollider([Bo1_Sphere_Aabb(aabbEnlargeFactor=INTR, label="bo1s"), Bo1_Wall_Aabb()]),
    InteractionLoop(
        [Ig2_Sphere_Sphere_ScGeom(interactionDetectionFactor=INTR, label="ig2ss"), Ig2_Wall_Sphere_ScGeom()],
        [Ip2_JCFpmMat_JCFpmMat_JCFpmPhys(cohesiveTresholdIteration=1, label="ip2")],
        [Law2_ScGeom_JCFpmPhys_JointedCohesiveFrictionalPM(recordCracks=True, Key="bench", label="law")],
    ),
    GlobalStiffnessTimeStepper(active=True, timeStepUpdateInterval=100, timestepSafetyCoefficient=SAFETY,
                               defaultDt=1e-10),
    NewtonIntegrator(damping=0.5, gravity=(0, 0, 0)),
    PyRunner(iterPeriod=EVERY, command="monitor()", label="mon"),
]

n_bonds = 0
st = {"peak": 0.0, "peak_closure": 0.0, "peak_iter": 0, "drop": None, "updates": 0,
      "stop": None, "max_mismatch": 0.0, "rows": []}


def platen_v(t):
    return V if t >= RAMP else V * 0.5 * (1.0 - math.cos(math.pi * t / RAMP))


def monitor():
    v = platen_v(O.time)
    O.bodies[top].state.vel = Vector3(0, 0, -v)
    O.bodies[bot].state.vel = Vector3(0, 0, v)
    ft = abs(O.forces.f(top)[2])
    fb = abs(O.forces.f(bot)[2])
    f = 0.5 * (ft + fb)
    closure = gap0 - (O.bodies[top].state.pos[2] - O.bodies[bot].state.pos[2])
    st["updates"] += O.interactions.countReal() * EVERY
    broken = law.nbTensCracks + law.nbShearCracks
    st["rows"].append((O.iter, closure, ft, fb, broken))
    if f > st["peak"]:
        st["peak"], st["peak_closure"], st["peak_iter"] = f, closure, O.iter
    if (st["drop"] is None and broken >= max(1, 0.02 * n_bonds) and f < 0.3 * st["peak"]
            and closure > st["peak_closure"]):
        st["drop"] = closure
    if st["drop"] is not None and closure >= st["drop"] + 0.01 * gap0:
        st["stop"] = "failure"
    elif closure >= 0.5 * gap0:
        st["stop"] = "max_closure"
    elif O.iter >= MAX_ITER:
        st["stop"] = "max_steps"
    if st["stop"]:
        O.pause()


# Bonds are made on the first step (cohesiveTresholdIteration=1) between spheres closer than
# INTR x (r1 + r2); afterwards contacts are detected at touching distance only.
O.step()
bo1s.aabbEnlargeFactor = 1.0
ig2ss.interactionDetectionFactor = 1.0
n_bonds = sum(1 for i in O.interactions if i.isReal and i.phys.isCohesive)
wall_bonds = sum(1 for i in O.interactions if i.isReal and i.phys.isCohesive and (top in (i.id1, i.id2) or bot in (i.id1, i.id2)))
it0 = O.iter
t0 = time.time()
O.run()
O.wait()
wall = time.time() - t0
steps = O.iter - it0
before_peak = [r for r in st["rows"] if r[0] <= st["peak_iter"] and 0.5 * (r[2] + r[3]) > 0.2 * st["peak"]]
mismatch = max((abs(r[2] - r[3]) / (0.5 * (r[2] + r[3])) for r in before_peak), default=0.0)
res = {
    "code": "yade " + str(getattr(getattr(yade, "config", None), "version", "?")),
    "law": "JCFpm",
    "threads": O.numThreads,
    "n_spheres": len(balls),
    "n_bonds": n_bonds,
    "wall_bonds": wall_bonds,
    "steps": steps,
    "wall_s": wall,
    "steps_per_s": steps / wall,
    "interaction_updates": st["updates"],
    "interaction_updates_per_s": st["updates"] / wall,
    "dt_s": O.dt,
    "simulated_time_s": O.time,
    "d_platen_m": gap0,
    "peak_force_n": st["peak"],
    "displacement_at_peak_m": st["peak_closure"],
    "sigma_f_pa": st["peak"] / gap0 ** 2,
    "n_broken": law.nbTensCracks + law.nbShearCracks,
    "n_broken_tension": law.nbTensCracks,
    "n_broken_shear": law.nbShearCracks,
    "max_force_mismatch_before_peak": mismatch,
    "stop_reason": st["stop"],
    "platen_velocity_m_s": V,
}
with open(out_json + ".tmp", "w") as f:
    json.dump(res, f, indent=1)
os.replace(out_json + ".tmp", out_json)
print(json.dumps(res))
