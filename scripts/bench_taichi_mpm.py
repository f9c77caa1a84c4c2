"""The MLS-MPM benchmark scene of `contactforge bench-mpm`, written the way Taichi's own
mpm99/mpm128 examples are (dense grid cleared every step, atomic scatter, one SVD per particle
in P2G for plasticity and stress), run on Taichi's CPU backend.

usage: python bench_taichi_mpm.py job.json  ->  prints one JSON object on stdout
The job gives the particles, material, grid, dt, steps and threads; the script reports CPU
seconds per step and the centre-of-mass height at the end, so the two codes can be compared.
"""
import json
import sys
import time

import numpy as np
import taichi as ti

job = json.load(open(sys.argv[1]))
ti.init(arch=ti.cpu, cpu_max_num_threads=job["threads"], default_fp=ti.f32, random_seed=0, log_level=ti.ERROR)

n = job["grid"]
dx, inv_dx = 1.0 / n, float(n)
dt = job["dt"]
positions = np.array(job["positions"], dtype=np.float32)
count = len(positions)
p_vol = job["particle_volume"]
p_mass = p_vol * job["density"]
E, nu = job["youngs"], job["poisson"]
mu, la = E / (2 * (1 + nu)), E * nu / ((1 + nu) * (1 - 2 * nu))
yield_strain = job["yield_stress"] / (2 * mu)
ground, friction = job["ground"], job["friction"]
gravity = ti.Vector(job["gravity"])
walls = 3

x = ti.Vector.field(3, ti.f32, count)
v = ti.Vector.field(3, ti.f32, count)
C = ti.Matrix.field(3, 3, ti.f32, count)
F = ti.Matrix.field(3, 3, ti.f32, count)
grid_v = ti.Vector.field(3, ti.f32, (n, n, n))
grid_m = ti.field(ti.f32, (n, n, n))


@ti.kernel
def init():
    for p in x:
        v[p] = ti.Vector.zero(ti.f32, 3)
        C[p] = ti.Matrix.zero(ti.f32, 3, 3)
        F[p] = ti.Matrix.identity(ti.f32, 3)


@ti.kernel
def substep():
    for I in ti.grouped(grid_m):
        grid_v[I] = ti.Vector.zero(ti.f32, 3)
        grid_m[I] = 0.0
    for p in x:
        Xp = x[p] * inv_dx
        base = int(Xp - 0.5)
        fx = Xp - base
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        U, sig, V = ti.svd(F[p])
        # Von Mises return mapping on the Hencky strain (volume preserving).
        eps = ti.Vector([ti.log(ti.max(sig[d, d], 1e-4)) for d in ti.static(range(3))])
        dev = eps - eps.sum() / 3.0
        norm = dev.norm()
        if norm > yield_strain:
            eps -= dev * ((norm - yield_strain) / norm)
            for d in ti.static(range(3)):
                sig[d, d] = ti.exp(eps[d])
            F[p] = U @ sig @ V.transpose()
        R = U @ V.transpose()
        J = sig[0, 0] * sig[1, 1] * sig[2, 2]
        stress = 2 * mu * (F[p] - R) @ F[p].transpose() + ti.Matrix.identity(ti.f32, 3) * la * J * (J - 1)
        affine = (-dt * p_vol * 4 * inv_dx * inv_dx) * stress + p_mass * C[p]
        for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
            offset = ti.Vector([i, j, k])
            dpos = (offset - fx) * dx
            weight = w[i][0] * w[j][1] * w[k][2]
            grid_v[base + offset] += weight * (p_mass * v[p] + affine @ dpos)
            grid_m[base + offset] += weight * p_mass
    for I in ti.grouped(grid_m):
        if grid_m[I] > 0:
            vel = grid_v[I] / grid_m[I] + dt * gravity
            if I[1] * dx <= ground and vel[1] < 0:
                vn = -vel[1]
                vel[1] = 0.0
                t = vel.norm()
                if t > 0:
                    vel *= ti.max(t - friction * vn, 0.0) / t
            for d in ti.static(range(3)):
                if (I[d] < walls and vel[d] < 0) or (I[d] >= n - walls and vel[d] > 0):
                    vel[d] = 0.0
            grid_v[I] = vel
    for p in x:
        Xp = x[p] * inv_dx
        base = int(Xp - 0.5)
        fx = Xp - base
        w = [0.5 * (1.5 - fx) ** 2, 0.75 - (fx - 1.0) ** 2, 0.5 * (fx - 0.5) ** 2]
        new_v = ti.Vector.zero(ti.f32, 3)
        new_C = ti.Matrix.zero(ti.f32, 3, 3)
        for i, j, k in ti.static(ti.ndrange(3, 3, 3)):
            offset = ti.Vector([i, j, k])
            dpos = offset - fx
            weight = w[i][0] * w[j][1] * w[k][2]
            g_v = grid_v[base + offset]
            new_v += weight * g_v
            new_C += 4 * inv_dx * weight * g_v.outer_product(dpos)
        v[p] = new_v
        C[p] = new_C
        x[p] += dt * new_v
        F[p] = (ti.Matrix.identity(ti.f32, 3) + dt * new_C) @ F[p]


x.from_numpy(positions)
init()
for _ in range(job["warmup"]):
    substep()
ti.sync()
cpu0, wall0 = time.process_time(), time.perf_counter()
for _ in range(job["steps"]):
    substep()
ti.sync()
cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
final = x.to_numpy()
print(json.dumps({
    "cpu_s": cpu,
    "wall_s": wall,
    "particle_steps_per_cpu_s": count * job["steps"] / cpu,
    "com_height": float(final[:, 1].mean()),
    "taichi": ".".join(map(str, ti.__version__)) if isinstance(ti.__version__, tuple) else str(ti.__version__),
}))
