//! `contactforge bench-refine`: the paper's Table II protocol on our own labels. For each
//! ground-truth grasp: palm moved 30 cm back, turned by a random rotation of up to 60 degrees and
//! shifted by up to 5 cm, fingers at rest (a failed attempt is retried once from the palm pose
//! fitting the rest fingertips onto the contacts); refine towards the label's target wrench
//! (task-oriented) and towards force closure. Success is the paper's rigid success: fingertips
//! within 5 mm of the surface, no hand sample deeper than 1 mm in the object, no finger-finger
//! sphere collision, and (task-oriented) the refined forces push the object in rapier onto the
//! target cloud within 1 mm mean distance; force closure, having no motion, must converge
//! (wrench residual < 1e-6). The share of task-oriented refinements that also converge is
//! printed too.

use crate::input::hands::{self, LoadedHand};
use crate::measure::median;
use contactforge_stages::object::label_scene;
use contactforge_stages::refine::optimize::{refine_with_restart, RefineParams, Refined};
use contactforge_stages::refine::physics::{self, SUCCESS_STEPS as PHYSICS_STEPS, SUCCESS_TOLERANCE as PHYSICS_TOLERANCE};
use contactforge_stages::refine::wrench::Aim;
use contactforge_stages::rigid::forces::Motion;
use contactforge_stages::rigid::scene::Scene;
use contactforge_stages::rigid::{generate, grid_cell, palm_isometry, Grasp, HandContext, LabelParams};
use contactforge_stages::seed;
use nalgebra::{Isometry3, Point3, Translation3, Unit, UnitQuaternion, Vector3, Vector6};
use rand::Rng;
use std::path::PathBuf;
use std::time::Instant;

pub fn bench_refine(
    meshes: &std::path::Path,
    hands_cfg: &[PathBuf],
    objects: usize,
    examples: usize,
    list_failures: bool,
) -> anyhow::Result<()> {
    let (recipe, objects_ready) = crate::bench::labels::preprocess(meshes, objects)?;
    println!("refinement, Table II protocol: {} objects x 2 scales, up to {examples} ground-truth grasps each", objects_ready.len());
    println!("(start: palm 30 cm back along its approach axis, random rotation <= 60 deg, shift <= 5 cm, fingers at rest;");
    println!(" an attempt that fails is retried once from the palm pose fitting the rest fingertips onto the contacts;");
    println!(" success: on the surface, penetration <= 1 mm, no finger collision, and physics reaches the target within 1 mm (task) or the residual < 1e-6 (force closure))");
    for h in hands_cfg {
        let hand: LoadedHand = hands::load(h)?;
        let params = LabelParams { examples, ..LabelParams::default() };
        let ctx = HandContext::new(&hand.model, &params);
        let cell = grid_cell(&hand.model, &params);
        let mut scenes = Vec::new();
        for o in &objects_ready {
            for s in [0.1, 0.2] {
                scenes.push(label_scene(&o.prepared, &o.cloud, recipe.objects.density, s, cell)?);
            }
        }
        let refine_params = RefineParams::default();
        let mut rng = seed::rng(9);
        let (mut ok_task, mut ok_fc, mut n, mut n_fc, mut converged_task) = (0usize, 0usize, 0usize, 0usize, 0usize);
        let mut ms = Vec::new();
        let mut reasons = std::collections::BTreeMap::<&str, usize>::new();
        for scene in &scenes {
            let (grasps, _) = generate(scene, &ctx, &params, &mut rng);
            for g in &grasps {
                let truth = palm_isometry(&g.palm_pose);
                let start = perturb(&truth, &hand, &mut rng);
                let tips: Vec<usize> = g.fingertip_ids.iter().map(|&t| t as usize).collect();
                let goals: Vec<Point3<f64>> = g.contact_points.iter().map(|p| Point3::from(*p)).collect();
                let motion = Motion { translation: Vector3::from(g.translation), rotation: Vector3::from(g.rotation) };
                let targets: Vec<Point3<f64>> = scene.points.iter().map(|p| motion.apply(p)).collect();
                n += 1;
                // Force closure is asked only of grasps whose contacts admit it.
                let task = Aim::Wrench(Vector6::from_row_slice(&g.target_wrench));
                let modes: Vec<(&str, Aim)> = if g.closure_forces.is_some() {
                    n_fc += 1;
                    vec![("task", task), ("closure", Aim::ForceClosure)]
                } else {
                    vec![("task", task)]
                };
                for (mode, aim) in modes {
                    let t0 = Instant::now();
                    let r = refine_with_restart(
                        scene,
                        &hand.model,
                        start,
                        hand.model.rest.clone(),
                        &tips,
                        &goals,
                        g.friction,
                        &aim,
                        &refine_params,
                    );
                    ms.push(t0.elapsed().as_secs_f64() * 1e3);
                    let verdict = judge(scene, &hand, g, &targets, &aim, &r, &refine_params);
                    // Converged implies on the surface, no penetration and no finger collision.
                    if mode == "task" && r.converged {
                        converged_task += 1;
                    }
                    match verdict {
                        Ok(()) if mode == "task" => ok_task += 1,
                        Ok(()) => ok_fc += 1,
                        Err(why) => {
                            *reasons.entry(why).or_default() += 1;
                            if list_failures {
                                let off: Vec<String> =
                                    r.contact_points.iter().zip(&goals).map(|(a, b)| format!("{:.1}", (a - b).norm() * 1e3)).collect();
                                println!("  failed {mode}: {why}; {} contacts, wrench residual {:.1e}, fingertips within {:.1} mm of the surface, {} iterations, penetration {:.2} mm, contacts [{}] mm from their goals",
                                tips.len(), r.residual, r.contact_error * 1e3, r.iterations, r.penetration * 1e3, off.join(", "));
                            }
                        }
                    }
                }
            }
        }
        let closure = if n_fc == 0 {
            "no force-closure grasps among them".to_string()
        } else {
            format!("force closure {:.1} % of the {n_fc} force-closure ones", crate::measure::percent(ok_fc, n_fc))
        };
        println!("\n{}: success task-oriented {:.1} % of {n} grasps, {closure} (paper, LeapHand: 91.9 / 95.1 %; our target for LeapHand >= 95 / 95); median {:.1} ms per refinement (target <= 50)",
            hand.model.name, crate::measure::percent(ok_task, n), median(ms));
        println!(
            "  task-oriented refinements that also reach a wrench residual below 1e-6: {:.1} %",
            crate::measure::percent(converged_task, n)
        );
        println!("  failures: {}", reasons.iter().map(|(r, c)| format!("{r} {c}")).collect::<Vec<_>>().join(", "));
    }
    Ok(())
}

/// The paper's rigid success for one refinement, or why it failed: a penetration-free grasp on
/// the surface whose forces move the object onto the target (task-oriented; its forces aim at
/// the unit wrench, so they are scaled by the label's wrench norm for the push), or that
/// converges (force closure, which has no motion to reach).
fn judge(
    scene: &Scene,
    hand: &LoadedHand,
    g: &Grasp,
    targets: &[Point3<f64>],
    aim: &Aim,
    r: &Refined,
    params: &RefineParams,
) -> Result<(), &'static str> {
    // `r.penetration` is the deepest of all the hand's collision samples.
    let penetrates = r.penetration > params.penetration_tolerance;
    let crossed = hand.model.self_collides(&hand.model.poses(&r.q));
    let on_surface = !r.retreated && r.contact_error < params.contact_distance;
    let reached = match aim {
        Aim::Wrench(_) if on_surface => {
            let scale = Vector6::from_row_slice(&g.wrench).norm();
            let forces: Vec<Vector3<f64>> = r.forces.iter().map(|f| f * scale).collect();
            let check = physics::check(
                &scene.points,
                targets,
                scene.mass,
                &scene.inertia,
                &r.contact_points,
                &forces,
                g.dt,
                PHYSICS_STEPS,
                PHYSICS_TOLERANCE,
            );
            check.success
        }
        _ => r.converged,
    };
    if r.retreated {
        Err("no penetration-free grasp reached")
    } else if !on_surface {
        Err("fingertips off the surface")
    } else if penetrates {
        Err("penetration")
    } else if crossed {
        Err("finger-finger collision")
    } else if !reached && matches!(aim, Aim::Wrench(_)) {
        Err("physics misses the target")
    } else if !reached {
        Err("wrench residual")
    } else {
        Ok(())
    }
}

fn perturb(truth: &Isometry3<f64>, hand: &LoadedHand, rng: &mut impl Rng) -> Isometry3<f64> {
    let approach = truth.rotation * hand.model.approach.into_inner();
    let axis = Unit::new_normalize(Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)));
    let turn = UnitQuaternion::from_axis_angle(&axis, rng.random_range(0.0..60f64.to_radians()));
    let shift = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)).normalize()
        * rng.random_range(0.0..0.05);
    let origin = Point3::from(truth.translation.vector) - approach * 0.3 + shift;
    Isometry3::from_parts(Translation3::from(origin.coords), turn * truth.rotation)
}
