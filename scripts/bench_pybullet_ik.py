"""PyBullet fingertip IK on the targets contactforge's bench writes (ManiFM's settings:
calculateInverseKinematics, 1000 iterations, residual threshold 1e-4, null space from the joint
limits with the mid-range rest pose). Prints a JSON summary on stdout.

usage: bench_pybullet_ik.py JOB.json
"""
import json
import sys
import time

import numpy as np
import pybullet as p


def main():
    job = json.load(open(sys.argv[1]))
    p.connect(p.DIRECT)
    robot = p.loadURDF(job["urdf"], useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE)
    joint_index, link_index = {}, {}
    movable = []
    for j in range(p.getNumJoints(robot)):
        info = p.getJointInfo(robot, j)
        joint_index[info[1].decode()] = j
        link_index[info[12].decode()] = j
        if info[2] != p.JOINT_FIXED:
            movable.append(j)
    order = [joint_index[n] for n in job["joints"]]
    lower = dict(zip(order, job["lower"]))
    upper = dict(zip(order, job["upper"]))
    ll = [lower[j] for j in movable]
    ul = [upper[j] for j in movable]
    jr = [u - l for l, u in zip(ll, ul)]
    rest = [(l + u) / 2 for l, u in zip(ll, ul)]
    within, elapsed = 0, 0.0
    for tip, target in zip(job["tips"], job["targets"]):
        for j, q in zip(movable, rest):
            p.resetJointState(robot, j, q)
        t0 = time.perf_counter()
        sol = p.calculateInverseKinematics(
            robot, link_index[tip], target, lowerLimits=ll, upperLimits=ul, jointRanges=jr, restPoses=rest,
            maxNumIterations=1000, residualThreshold=1e-4,
        )
        elapsed += time.perf_counter() - t0
        for j, q in zip(movable, sol):
            p.resetJointState(robot, j, q)
        reached = np.array(p.getLinkState(robot, link_index[tip], computeForwardKinematics=True)[4])
        within += int(np.linalg.norm(reached - np.array(target)) <= 5e-3)
    n = len(job["targets"])
    print(json.dumps({"within_5mm": within / n, "ms_per_solve": 1e3 * elapsed / n, "targets": n}))


if __name__ == "__main__":
    main()
