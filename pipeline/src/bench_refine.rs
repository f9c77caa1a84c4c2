//! `contactforge bench-refine`: the paper's Table II protocol on our own labels. For each
//! ground-truth grasp: palm moved 30 cm back, turned by a random rotation of up to 60 degrees and
//! shifted by up to 5 cm, fingers at rest (a failed attempt is retried once from the palm pose
//! fitting the rest fingertips onto the contacts); refine towards the label's target wrench
//! (task-oriented) and towards force closure; success = converged (wrench residual < 1e-6,
//! fingertips within 5 mm of the surface), no hand sample deeper than 1 mm in the object, and no
//! finger-finger sphere collision.

use crate::bench::median;
use crate::hands::{self, LoadedHand};
use crate::labels::scene_at;
use contactforge_stages::grasp::{generate, grid_cell, palm_isometry, HandContext, LabelParams};
use contactforge_stages::refine::optimize::{refine_with_restart, RefineParams};
use contactforge_stages::seed;
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use rand::Rng;
use std::path::PathBuf;
use std::time::Instant;

pub fn bench_refine(meshes: &std::path::Path, hands_cfg: &[PathBuf], objects: usize, examples: usize) -> anyhow::Result<()> {
    let (recipe, objects_ready) = crate::bench_labels::preprocess(meshes, objects)?;
    println!("refinement, Table II protocol: {} objects x 2 scales, up to {examples} ground-truth grasps each", objects);
    println!("(start: palm 30 cm back along its approach axis, random rotation <= 60 deg, shift <= 5 cm, fingers at rest;");
    println!(" an attempt that fails is retried once from the palm pose fitting the rest fingertips onto the contacts)");
    for h in hands_cfg {
        let hand: LoadedHand = hands::load(h, 0)?;
        let params = LabelParams { examples, ..LabelParams::default() };
        let ctx = HandContext::new(&hand.model, &params, 0);
        let cell = grid_cell(&hand.model, &params);
        let mut scenes = Vec::new();
        for o in &objects_ready {
            for s in [0.1, 0.2] {
                scenes.push(scene_at(&o.prepared, &o.cloud, &o.regions, &[], recipe.objects.density, s, cell)?);
            }
        }
        let mut rng = seed::rng(9);
        let (mut ok_task, mut ok_fc, mut n, mut n_fc) = (0, 0, 0, 0);
        let mut ms = Vec::new();
        let mut reasons = std::collections::BTreeMap::<&str, usize>::new();
        for scene in &scenes {
            let (grasps, _) = generate(scene, &ctx, &params, &mut rng);
            for g in &grasps {
                let truth = palm_isometry(&g.palm_pose);
                let start = perturb(&truth, &hand, &mut rng);
                let tips: Vec<usize> = g.fingertip_ids.iter().map(|&t| t as usize).collect();
                let goals: Vec<Point3<f64>> = g.contact_points.iter().map(|p| Point3::from(*p)).collect();
                n += 1;
                // Force closure is asked only of grasps whose contacts admit it.
                let modes: Vec<(&str, Option<Vector6<f64>>)> = if g.closure_forces.is_some() {
                    n_fc += 1;
                    vec![("task", Some(Vector6::from_row_slice(&g.target_wrench))), ("closure", None)]
                } else {
                    vec![("task", Some(Vector6::from_row_slice(&g.target_wrench)))]
                };
                for (mode, target) in modes {
                    let t0 = Instant::now();
                    let r = refine_with_restart(scene, &hand.model, start, hand.model.rest.clone(), &tips, &goals, g.friction, target.as_ref(), &RefineParams::default());
                    ms.push(t0.elapsed().as_secs_f64() * 1e3);
                    let world: Vec<Isometry3<f64>> = hand.model.poses(&r.q).into_iter().map(|p| r.palm_pose * p).collect();
                    let depth = (0..hand.model.kin.links.len())
                        .flat_map(|l| hand.model.link_points[l].iter().map(move |p| (l, *p)))
                        .map(|(l, p)| -scene.signed_distance(&(world[l] * p)))
                        .fold(0.0, f64::max);
                    let crossed = hand.model.self_collides(&hand.model.poses(&r.q));
                    let success = r.converged && depth <= 1e-3 && !crossed;
                    if success {
                        if mode == "task" { ok_task += 1 } else { ok_fc += 1 }
                    } else {
                        let why = if !r.converged && r.contact_error >= 5e-3 {
                            "fingertips off the surface"
                        } else if !r.converged {
                            "wrench residual"
                        } else if crossed {
                            "finger-finger collision"
                        } else {
                            "penetration"
                        };
                        *reasons.entry(why).or_default() += 1;
                    }
                }
            }
        }
        let pct = |a: usize, b: usize| 100.0 * a as f64 / b.max(1) as f64;
        println!("\n{}: success task-oriented {:.1} % of {n} grasps, force closure {:.1} % of the {n_fc} force-closure ones (paper, LeapHand: 91.9 / 95.1 %; target >= 95 / 95); median {:.1} ms per refinement (target <= 50)",
            hand.model.name, pct(ok_task, n), pct(ok_fc, n_fc), median(ms));
        println!("  failures: {}", reasons.iter().map(|(r, c)| format!("{r} {c}")).collect::<Vec<_>>().join(", "));
    }
    Ok(())
}

fn perturb(truth: &Isometry3<f64>, hand: &LoadedHand, rng: &mut impl Rng) -> Isometry3<f64> {
    let approach = truth.rotation * hand.model.approach.into_inner();
    let axis = Unit::new_normalize(Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)));
    let turn = UnitQuaternion::from_axis_angle(&axis, rng.random_range(0.0..60f64.to_radians()));
    let shift = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).normalize() * rng.random_range(0.0..0.05);
    let origin = Point3::from(truth.translation.vector) - approach * 0.3 + shift;
    Isometry3::from_parts(Translation3::from(origin.coords), turn * truth.rotation)
}
