//! Forward kinematics and point Jacobians of a [`Kinematics`] tree, in the root link's frame.

use super::model::{JointKind, Kinematics};
use nalgebra::{DMatrix, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

impl Kinematics {
    /// Pose of every link in the root frame for the actuated variables `q`.
    pub fn link_poses(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        debug_assert_eq!(q.len(), self.dof());
        let mut poses = vec![Isometry3::identity(); self.links.len()];
        for joint in &self.joints {
            let mut local = joint.origin;
            if let Some(d) = joint.drive {
                let x = d.multiplier * q[d.var] + d.offset;
                local *= match joint.kind {
                    JointKind::Revolute => Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_axis_angle(&joint.axis, x)),
                    JointKind::Prismatic => {
                        Isometry3::from_parts(Translation3::from(joint.axis.into_inner() * x), UnitQuaternion::identity())
                    }
                    JointKind::Fixed => Isometry3::identity(),
                };
            }
            poses[joint.child] = poses[joint.parent] * local;
        }
        poses
    }

    /// d(point)/dq for a point fixed in `link` (given in the root frame at `poses`), 3 x dof.
    pub fn point_jacobian(&self, poses: &[Isometry3<f64>], link: usize, point: &Point3<f64>) -> DMatrix<f64> {
        let mut jac = DMatrix::zeros(3, self.dof());
        self.add_point_jacobian(poses, link, point, &mut jac, 0);
        jac
    }

    /// Add d(point)/dq into rows `row..row+3` of `jac`.
    pub(crate) fn add_point_jacobian(
        &self,
        poses: &[Isometry3<f64>],
        link: usize,
        point: &Point3<f64>,
        jac: &mut DMatrix<f64>,
        row: usize,
    ) {
        let mut l = link;
        while let Some(j) = self.links[l].parent_joint {
            let joint = &self.joints[j];
            if let Some(d) = joint.drive {
                // The joint frame is the child frame (motion about/along the axis keeps the axis).
                let frame = poses[joint.child];
                let axis: Vector3<f64> = frame.rotation * joint.axis.into_inner();
                let column = match joint.kind {
                    JointKind::Revolute => axis.cross(&(point - Point3::from(frame.translation.vector))),
                    JointKind::Prismatic => axis,
                    JointKind::Fixed => Vector3::zeros(),
                } * d.multiplier;
                for r in 0..3 {
                    jac[(row + r, d.var)] += column[r];
                }
            }
            l = joint.parent;
        }
    }
}
