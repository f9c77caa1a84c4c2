//! Hand kinematics and rigid labels on the built-in hand (primitives only, no external files).

use contactforge_stages::hand::spec::HandSpec;
use contactforge_stages::hand::{geometry, ik, HandModel};
use contactforge_stages::procedural::box_mesh;
use contactforge_stages::rigid::scene::Scene;
use contactforge_stages::rigid::{dense, forces, generate, HandContext, LabelParams};
use contactforge_stages::surface::{self, CloudParams};
use contactforge_stages::{mass, regions, seed};
use nalgebra::{DMatrix, Point3, Vector3};
use rand::Rng;

const URDF: &str = include_str!("../../manifests/hands/forge_hand.urdf");
const SPEC: &str = include_str!("../../manifests/hands/forge_hand.toml");

fn forge_hand() -> HandModel {
    let spec: HandSpec = toml::from_str(SPEC).unwrap();
    let robot = urdf_rs::read_from_string(URDF).unwrap();
    let geometry = geometry::from_urdf(&robot, &mut |f: &str| Err(format!("no mesh files expected, got {f}"))).unwrap();
    HandModel::build(&spec, robot, &geometry, 7).unwrap()
}

fn random_q(hand: &HandModel, rng: &mut impl Rng) -> Vec<f64> {
    hand.kin.variables.iter().map(|v| rng.random_range(v.lower..=v.upper)).collect()
}

#[test]
fn jacobians_match_finite_differences() {
    let hand = forge_hand();
    let mut rng = seed::rng(1);
    let h = 1e-6;
    for _ in 0..50 {
        let q = random_q(&hand, &mut rng);
        let poses = hand.poses(&q);
        for link in 0..hand.kin.links.len() {
            let local = Point3::new(rng.random_range(-0.02..0.02), rng.random_range(-0.02..0.02), rng.random_range(-0.02..0.02));
            let analytic = hand.kin.point_jacobian(&poses, link, &(poses[link] * local));
            let mut numeric = DMatrix::zeros(3, hand.kin.dof());
            for v in 0..hand.kin.dof() {
                let (mut qp, mut qm) = (q.clone(), q.clone());
                qp[v] += h;
                qm[v] -= h;
                let d = (hand.poses(&qp)[link] * local - hand.poses(&qm)[link] * local) / (2.0 * h);
                numeric.set_column(v, &d);
            }
            let err = (&analytic - &numeric).amax();
            assert!(err < 1e-7, "link {} jacobian error {err}", hand.kin.links[link].name);
        }
    }
}

#[test]
fn mimic_joints_follow_their_leader() {
    let hand = forge_hand();
    // forge_hand's distal joints mimic the middle ones with multiplier 0.8.
    let j = hand.kin.joints.iter().find(|j| j.name == "finger_a_joint_2").unwrap();
    let d = j.drive.unwrap();
    assert_eq!(hand.kin.variables[d.var].name, "finger_a_joint_1");
    assert_eq!(d.multiplier, 0.8);
    assert_eq!(hand.kin.dof(), 6);
}

#[test]
fn ik_reaches_fk_reachable_targets() {
    let hand = forge_hand();
    let mut rng = seed::rng(2);
    let params = ik::IkParams::default();
    let (mut reached, mut total) = (0, 0);
    for _ in 0..200 {
        let goal = random_q(&hand, &mut rng);
        let poses = hand.poses(&goal);
        for g in &hand.groups {
            let targets: Vec<_> = g.tips.iter().map(|&t| (t, hand.tip_position(&poses, t))).collect();
            let sol = ik::solve(&hand, &g.vars, &targets, &hand.rest, &params, &mut rng);
            total += 1;
            let err = targets.iter().map(|(t, p)| (hand.tip_position(&hand.poses(&sol.q), *t) - p).norm()).fold(0.0, f64::max);
            assert!((err - sol.error).abs() < 1e-9, "reported error must be the true error");
            if err <= 5e-3 {
                reached += 1;
            }
            for (x, v) in sol.q.iter().zip(&hand.kin.variables) {
                assert!(*x >= v.lower && *x <= v.upper, "IK left the joint limits");
            }
        }
    }
    let rate = reached as f64 / total as f64;
    assert!(rate >= 0.95, "IK reached {reached}/{total}");
}

/// A 12 x 9.6 x 7.2 cm box of density 500 with its cloud and regions.
fn box_scene(params: &LabelParams) -> Scene {
    let s = 0.12;
    let mesh = box_mesh([s, s * 0.8, s * 0.6]);
    let cloud = surface::sample(&mesh, &CloudParams::default(), 5);
    let reg = regions::regions(&cloud.points, &cloud.normals, 32, 6);
    let mp = mass::mass_properties(&mesh);
    let density = 500.0;
    let inertia = mp.inertia_unit_density.map(|r| r.map(|x| x * density));
    Scene::new(&mesh, &cloud.points, &cloud.normals, &reg, mp.volume * density, inertia, params.reach + 0.01).unwrap()
}

#[test]
fn labels_on_a_box_satisfy_their_invariants() {
    let hand = forge_hand();
    let params = LabelParams { examples: 12, ..Default::default() };
    let scene = box_scene(&params);
    let ctx = HandContext::new(&hand, &params);
    let (examples, stats) = generate(&scene, &ctx, &params, &mut seed::rng(11));
    assert!(examples.len() >= 6, "only {} examples: {stats:?}", examples.len());
    let (again, _) = generate(&scene, &ctx, &params, &mut seed::rng(11));
    assert_eq!(serde_json::to_string(&examples).unwrap(), serde_json::to_string(&again).unwrap(), "labels must be deterministic");
    for e in &examples {
        assert!(!e.contact_ids.is_empty());
        let mut w = [0.0; 6];
        for k in 0..e.contact_ids.len() {
            let p = Vector3::from(e.contact_points[k]);
            let tip = Vector3::from(e.fingertip_points[k]);
            assert!((p - tip).norm() <= 5e-3, "fingertip {} mm from its contact", (p - tip).norm() * 1e3);
            assert!(scene.signed_distance(&Point3::from(p)).abs() < 1e-5, "contact point off the surface");
            let f = Vector3::from(e.forces[k]);
            assert!(forces::in_cone(&f, &Vector3::from(e.contact_normals[k]), e.friction));
            let t = p.cross(&f);
            for (i, c) in [f.x, f.y, f.z, t.x, t.y, t.z].iter().enumerate() {
                w[i] += c;
            }
        }
        for i in 0..6 {
            assert!((w[i] - e.wrench[i]).abs() < 1e-9);
        }
        let view = scene.view();
        let d = dense(e, &view, &hand);
        let deepest =
            d.hand_points.iter().map(|p| -scene.signed_distance(&Point3::new(p[0] as f64, p[1] as f64, p[2] as f64))).fold(0.0, f64::max);
        assert!(deepest <= 1e-3, "hand {} mm inside the box", deepest * 1e3);
        assert_eq!(d.heatmap.len(), 2048);
        for &i in &e.contact_ids {
            assert!((d.heatmap[i as usize] - 1.0).abs() < 1e-6);
        }
    }
}

#[test]
fn broken_urdfs_are_reported_by_name() {
    let spec: HandSpec = toml::from_str(SPEC).unwrap();
    let cases = [
        ("<mimic joint=\"finger_a_joint_1\" multiplier=\"0.8\"/>", "<mimic joint=\"no_such_joint\"/>", "no_such_joint"),
        (
            "<parent link=\"finger_b_distal\"/><child link=\"finger_b_tip\"/>",
            "<parent link=\"finger_b_distal\"/><child link=\"ghost\"/>",
            "ghost",
        ),
        ("<origin xyz=\"0 0 0.0400\"/>", "<origin xyz=\"0 NaN 0.0400\"/>", "non-finite origin"),
        ("name=\"finger_c_joint_0\" type=\"revolute\"", "name=\"finger_c_joint_0\" type=\"floating\"", "finger_c_joint_0"),
        // The palm becomes a child of a fingertip: a cycle.
        ("</robot>", "<joint name=\"loop\" type=\"fixed\"><parent link=\"finger_a_tip\"/><child link=\"palm\"/></joint></robot>", "loop"),
    ];
    for (from, to, expect) in cases {
        assert!(URDF.contains(from), "test case does not apply: {from}");
        let text = URDF.replacen(from, to, 1);
        let result = urdf_rs::read_from_string(&text).map_err(|e| e.to_string()).and_then(|robot| {
            let g = geometry::from_urdf(&robot, &mut |f: &str| Err(format!("no mesh {f}"))).map_err(|e| format!("{e:#}"))?;
            HandModel::build(&spec, robot, &g, 0).map(|_| ()).map_err(|e| e.to_string())
        });
        let msg = result.expect_err(&format!("{expect}: accepted"));
        assert!(msg.contains(expect), "message {msg:?} does not name {expect:?}");
    }
}

/// The LEAP hand's kinematics from ../shared (meshes are irrelevant to IK: a small box stands
/// in for each, so this test needs no mesh loader).
#[test]
fn ik_reaches_fk_reachable_leap_hand_targets() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let Ok(urdf) = std::fs::read_to_string(root.join("../shared/assets/hands/leap_hand/robot.urdf")) else {
        eprintln!("skipped: ../shared/assets is not present");
        return;
    };
    let spec: HandSpec = toml::from_str(&std::fs::read_to_string(root.join("manifests/hands/leap_hand.toml")).unwrap()).unwrap();
    let robot = urdf_rs::read_from_string(&urdf).unwrap();
    let geometry = geometry::from_urdf(&robot, &mut |_: &str| Ok(box_mesh([0.01; 3]))).unwrap();
    let hand = HandModel::build(&spec, robot, &geometry, 1).unwrap();
    assert_eq!(hand.kin.dof(), 16);
    let mid = hand.kin.mid_pose();
    let mut rng = seed::rng(5);
    let (mut reached, mut total) = (0, 0);
    let start = std::time::Instant::now();
    for _ in 0..250 {
        let goal = random_q(&hand, &mut rng);
        let poses = hand.poses(&goal);
        for g in &hand.groups {
            let t = g.tips[0];
            let sol = ik::solve(&hand, &g.vars, &[(t, hand.tip_position(&poses, t))], &mid, &ik::IkParams::default(), &mut rng);
            total += 1;
            reached += usize::from(sol.error <= 5e-3);
        }
    }
    let rate = reached as f64 / total as f64;
    println!("leap_hand IK: {reached}/{total} within 5 mm, {:.3} ms per solve", start.elapsed().as_secs_f64() * 1e3 / total as f64);
    assert!(rate >= 0.95, "IK reached only {reached}/{total}");
}

#[test]
fn refinement_from_ground_truth_converges_where_it_starts() {
    // Two aims per label: its wrench, and (articulated mode) one generalized force about a
    // hinge beside the box, `projection . wrench`, the fixed base taking the rest.
    use contactforge_stages::refine::optimize::{refine, RefineParams};
    use contactforge_stages::refine::wrench::{grasp_map, Aim};
    use contactforge_stages::rigid::palm_isometry;
    use nalgebra::{Vector3, Vector6};
    let hand = forge_hand();
    let params = LabelParams { examples: 6, ..Default::default() };
    let scene = box_scene(&params);
    let ctx = HandContext::new(&hand, &params);
    let (examples, _) = generate(&scene, &ctx, &params, &mut seed::rng(11));
    assert!(!examples.is_empty());
    let (axis, origin) = (Vector3::z(), Vector3::new(0.2, -0.1, 0.0));
    let projection = Vector6::from_row_slice(&[origin.cross(&axis).as_slice(), axis.as_slice()].concat());
    for e in &examples {
        let tips: Vec<usize> = e.fingertip_ids.iter().map(|&t| t as usize).collect();
        let goals: Vec<Point3<f64>> = e.contact_points.iter().map(|p| Point3::from(*p)).collect();
        let effort = projection.dot(&Vector6::from_row_slice(&e.wrench));
        for aim in [Aim::Wrench(Vector6::from_row_slice(&e.target_wrench)), Aim::Joint { projection, effort }] {
            let r = refine(
                &scene,
                &hand,
                palm_isometry(&e.palm_pose),
                e.joint_pos.clone(),
                &tips,
                &goals,
                e.friction,
                &aim,
                &RefineParams::default(),
            );
            assert!(r.converged, "{aim:?}: did not converge: residual {:.2e}, fingertip error {:.2} mm", r.residual, r.contact_error * 1e3);
            for (f, n) in r.forces.iter().zip(&r.contact_normals) {
                assert!(forces::in_cone(f, n, e.friction * (1.0 + 1e-6)), "a refined force leaves its cone");
            }
            // The residual, recomputed from the returned forces at the returned contacts.
            let f = nalgebra::DVector::from_iterator(3 * r.forces.len(), r.forces.iter().flat_map(|f| [f.x, f.y, f.z]));
            let net = Vector6::from_column_slice((grasp_map(&r.contact_points, &Point3::origin()) * f).as_slice());
            let residual = match aim {
                Aim::Wrench(w) => (net - w).norm(),
                Aim::Joint { projection, effort } => (projection.dot(&net) - effort).abs(),
                Aim::ForceClosure => unreachable!(),
            };
            assert!(residual < 1e-6, "{aim:?}: the returned forces miss by {residual:.2e}");
        }
    }
}

#[test]
fn refinement_never_returns_a_penetrating_pose() {
    use contactforge_stages::refine::optimize::{refine, RefineParams};
    use contactforge_stages::refine::wrench::Aim;
    use contactforge_stages::rigid::palm_isometry;
    use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion};
    let hand = forge_hand();
    let params = LabelParams { examples: 8, ..Default::default() };
    let scene = box_scene(&params);
    let ctx = HandContext::new(&hand, &params);
    let (examples, _) = generate(&scene, &ctx, &params, &mut seed::rng(12));
    let mut rng = seed::rng(13);
    let mut converged = 0;
    for e in &examples {
        let truth = palm_isometry(&e.palm_pose);
        for back in [0.0, 0.1, 0.3] {
            // Palm pushed back along its approach axis, turned and shifted at random.
            let approach = truth.rotation * hand.approach.into_inner();
            let axis = Unit::new_normalize(nalgebra::Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ));
            let turn = UnitQuaternion::from_axis_angle(&axis, rng.random_range(0.0..1.0));
            let start = Isometry3::from_parts(Translation3::from(truth.translation.vector - approach * back), turn * truth.rotation);
            let tips: Vec<usize> = e.fingertip_ids.iter().map(|&t| t as usize).collect();
            let goals: Vec<Point3<f64>> = e.contact_points.iter().map(|p| Point3::from(*p)).collect();
            let w = nalgebra::Vector6::from_row_slice(&e.target_wrench);
            let r = refine(&scene, &hand, start, hand.rest.clone(), &tips, &goals, e.friction, &Aim::Wrench(w), &RefineParams::default());
            converged += usize::from(r.converged);
            // Deterministic: the same inputs give the same pose, joints and forces, bit for bit.
            let again =
                refine(&scene, &hand, start, hand.rest.clone(), &tips, &goals, e.friction, &Aim::Wrench(w), &RefineParams::default());
            assert!(again.palm_pose == r.palm_pose && again.q == r.q && again.forces == r.forces, "refinement is not deterministic");
            // Independent depth check over every collision sample of the returned pose.
            let world: Vec<Isometry3<f64>> = hand.poses(&r.q).into_iter().map(|p| r.palm_pose * p).collect();
            let deepest = (0..hand.kin.links.len())
                .flat_map(|l| hand.link_points[l].iter().map(move |p| (l, *p)))
                .map(|(l, p)| -scene.signed_distance(&(world[l] * p)))
                .fold(0.0, f64::max);
            if r.penetration.is_finite() {
                assert!(deepest <= 1e-3 + 1e-9, "returned pose is {:.2} mm inside", deepest * 1e3);
            }
        }
    }
    println!("refinement converged in {converged} of {} starts", examples.len() * 3);
}

/// The label scene of a mesh (cloud, regions, unit density).
fn scene_of(mesh: &contactforge_stages::TriMesh) -> Scene {
    let cloud = surface::sample(mesh, &CloudParams::default(), 5);
    let reg = regions::regions(&cloud.points, &cloud.normals, 32, 6);
    let mp = mass::mass_properties(mesh);
    assert!(mp.volume > 0.0, "outward winding expected");
    Scene::new(mesh, &cloud.points, &cloud.normals, &reg, mp.volume, mp.inertia_unit_density, 0.03).unwrap()
}

/// A square pyramid, apex at `apex` pointing up +z, 3 cm tall, base 4 cm wide (outward faces).
fn spike(apex: Point3<f64>) -> contactforge_stages::TriMesh {
    let (h, w) = (0.03, 0.02);
    let a = [apex.x, apex.y, apex.z];
    let base = |dx: f64, dy: f64| [apex.x + dx * w, apex.y + dy * w, apex.z - h];
    let vertices = vec![a, base(-1.0, -1.0), base(1.0, -1.0), base(1.0, 1.0), base(-1.0, 1.0)];
    let faces = vec![[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1], [1, 4, 3], [1, 3, 2]];
    contactforge_stages::TriMesh::new(vertices, faces)
}

/// Depth of the deepest collision sample inside the object: what the samples alone would judge.
fn sampled_depth(scene: &Scene, hand: &HandModel, world: &[nalgebra::Isometry3<f64>]) -> f64 {
    let pts = (0..hand.kin.links.len()).flat_map(|l| hand.link_points[l].iter().map(move |p| world[l] * p));
    scene.penetration(pts, 0.0)
}

#[test]
fn a_corner_between_two_samples_is_judged_on_the_exact_geometry() {
    use contactforge_stages::rigid::exact::object_depth;
    let hand = forge_hand();
    let world = hand.poses(&hand.rest);
    let palm = hand.palm;
    let all: Vec<usize> = (0..hand.kin.links.len()).collect();
    // The palm disc's bottom face (z = 0, radius 4.5 cm in the palm frame): the point of it
    // farthest from every collision sample, within 3 cm of the axis.
    let samples: Vec<Point3<f64>> = hand.link_points[palm].iter().map(|p| world[palm] * p).collect();
    let mut gap = (0.0, Point3::origin());
    for i in -60..=60 {
        for j in -60..=60 {
            let p = Point3::new(i as f64 * 5e-4, j as f64 * 5e-4, 0.0);
            if p.coords.norm() > 0.03 {
                continue;
            }
            let d = samples.iter().map(|s| (s - p).norm()).fold(f64::INFINITY, f64::min);
            if d > gap.0 {
                gap = (d, p);
            }
        }
    }
    assert!(gap.0 > 1.5e-3, "samples are denser than expected: largest gap {:.2} mm", gap.0 * 1e3);
    for poke in [2e-3, 5e-4] {
        let scene = scene_of(&spike(gap.1 + Vector3::new(0.0, 0.0, poke)));
        let sampled = sampled_depth(&scene, &hand, &world);
        let exact = object_depth(&scene, &hand, &world, &all);
        println!(
            "spike {:.1} mm into the palm between samples: samples see {:.3} mm, exact {:.3} mm",
            poke * 1e3,
            sampled * 1e3,
            exact * 1e3
        );
        assert!(sampled < 0.8e-3, "the samples should miss it (saw {:.3} mm)", sampled * 1e3);
        assert!((exact - poke).abs() < 1e-4, "exact depth {:.3} mm, true {:.3} mm", exact * 1e3, poke * 1e3);
    }
    // 2 mm is rejected by the 0.8 mm generator tolerance and the 1 mm judge; 0.5 mm passes both.
}

#[test]
fn a_fingertip_pressed_into_a_face_is_measured_exactly() {
    use contactforge_stages::rigid::exact::object_depth;
    let hand = forge_hand();
    let world = hand.poses(&hand.rest);
    let all: Vec<usize> = (0..hand.kin.links.len()).collect();
    let tip = hand.tip_position(&world, 0);
    let r = hand.tips[0].radius;
    // A box whose top face lies `press` below the top of fingertip 0's sphere (which rests
    // pointing straight up): the sphere sinks `press` into the face from above.
    for press in [3e-3, 1.2e-3, 4e-4] {
        let size = [0.2, 0.2, 0.1];
        let mesh = box_mesh(size);
        // The box's bottom face sits `press` below the top of the sphere.
        let above = contactforge_stages::TriMesh::new(
            mesh.vertices.iter().map(|v| [v[0] + tip.x, v[1] + tip.y, v[2] + (tip.z + r - press) + size[2] / 2.0]).collect(),
            mesh.faces.clone(),
        );
        let scene = scene_of(&above);
        let exact = object_depth(&scene, &hand, &world, &all);
        assert!((exact - press).abs() < 1e-4, "fingertip {:.2} mm into the face: exact {:.3} mm", press * 1e3, exact * 1e3);
    }
}

#[test]
fn overlapping_fingers_are_caught_where_parrys_contact_misses_them() {
    // A demo label of the first wave: fingers b and c cross, their distal cylinders (radius
    // 8 mm) 12 mm apart axis to axis. parry's contact query reports them 2.7 mm apart here.
    let hand = forge_hand();
    let q = [0.0, 0.0, 0.375, 0.4, 0.03134939, 0.53409103];
    let poses = hand.poses(&q);
    let (b, c) = (hand.kin.link("finger_b_distal").unwrap(), hand.kin.link("finger_c_distal").unwrap());
    let depth = hand.exact.pair_depth(&poses, b, c);
    assert!(depth > 3e-3, "distal links overlap by about 4 mm, measured {:.2} mm", depth * 1e3);
    assert!(hand.self_collides(&poses));
    assert!(!hand.self_collides(&hand.poses(&hand.rest)), "the rest pose is free");
}

fn obj(path: &std::path::Path) -> contactforge_stages::TriMesh {
    let text = std::fs::read_to_string(path).unwrap();
    let mut v = Vec::new();
    let mut f = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        match it.next() {
            Some("v") => {
                let c: Vec<f64> = it.take(3).map(|x| x.parse().unwrap()).collect();
                v.push([c[0], c[1], c[2]]);
            }
            Some("f") => {
                let ids: Vec<u32> = it.map(|x| x.split('/').next().unwrap().parse::<u32>().unwrap() - 1).collect();
                for k in 1..ids.len() - 1 {
                    f.push([ids[0], ids[k], ids[k + 1]]);
                }
            }
            _ => {}
        }
    }
    contactforge_stages::TriMesh::new(v, f)
}

#[test]
fn a_fingertip_inside_a_neighbouring_finger_hull_is_measured() {
    // A leap_hand label of the first wave: the index fingertip (a 13.4 mm sphere) reaches into
    // the middle finger's distal link; the sphere's centre is 6.78 mm outside that link's hull
    // (trimesh's and parry's triangle-mesh distance agree), so they overlap by 6.62 mm. parry's
    // GJK on the 519-vertex hull put the centre 13.35 mm away (0.05 mm of overlap).
    let Some(hand) = leap_hand_with_meshes() else {
        eprintln!("skipped: ../shared/assets is not present");
        return;
    };
    let q = [
        0.26637882730480256,
        0.6643391365516661,
        0.7058431541512137,
        1.4414601819408583,
        -0.8060233170711101,
        1.2596190862284158,
        1.108746416645328,
        0.43839959109287086,
        0.11291236857194642,
        1.7118975261072236,
        0.6505068107915742,
        0.1715324811300189,
        0.58265402102117,
        0.42373573035502854,
        1.1876816257357186,
        0.0211978543734557,
    ];
    let poses = hand.poses(&q);
    let (a, b) = (hand.kin.link("index_tip").unwrap(), hand.kin.link("dip_2").unwrap());
    let depth = hand.exact.pair_depth(&poses, a, b);
    assert!((depth - 6.62e-3).abs() < 3e-4, "overlap {:.2} mm, expected 6.62 mm", depth * 1e3);
    assert!(hand.self_collides(&poses));
}

#[test]
fn a_wanted_contact_distribution_is_honoured_exactly() {
    use contactforge_stages::rigid::ContactCounts;
    let counts: ContactCounts = toml::from_str::<std::collections::BTreeMap<String, f64>>("2 = 1\n3 = 2\n").unwrap().try_into().unwrap();
    // 7 examples at weights 1:2 are 2.33 and 4.67: floors 2 and 4, the larger remainder (3
    // contacts, 0.67) gets the seventh.
    assert_eq!(counts.quotas(7), vec![(2, 2), (3, 5)]);
    assert_eq!(counts.quotas(0), vec![(2, 0), (3, 0)]);
    let hand = forge_hand();
    let params = LabelParams { examples: 6, contacts: Some(counts), ..Default::default() };
    let scene = box_scene(&params);
    let ctx = HandContext::new(&hand, &params);
    let (examples, stats) = generate(&scene, &ctx, &params, &mut seed::rng(3));
    let got: Vec<usize> = examples.iter().map(|e| e.contact_points.len()).collect();
    assert_eq!(got, vec![2, 2, 3, 3, 3, 3], "{stats:?}");
    assert_eq!(stats.contacts, vec![0, 0, 2, 4]);
    // Bad tables are refused with the reason.
    for (table, why) in [("0 = 1", "at least 1"), ("two = 1", "whole number"), ("2 = -1", ">= 0"), ("2 = 0", "positive weight")] {
        let err = ContactCounts::try_from(toml::from_str::<std::collections::BTreeMap<String, f64>>(table).unwrap()).unwrap_err();
        assert!(err.to_string().contains(why), "{table}: {err}");
    }
}

/// Signed distance to a box of half extents `h` centred at the origin (negative inside).
fn box_sdf(q: &Vector3<f64>, h: &Vector3<f64>) -> f64 {
    let d = q.abs() - h;
    d.map(|x| x.max(0.0)).norm() + d.max().min(0.0)
}

/// Depth of `q` (element frame) inside a sphere or a z-axis cylinder (0 outside).
fn primitive_depth(solid: &contactforge_stages::hand::collision::Solid, q: &Vector3<f64>) -> f64 {
    use contactforge_stages::hand::collision::Solid;
    match solid {
        Solid::Sphere(r) => (r - q.norm()).max(0.0),
        Solid::Cylinder { radius, length } => (radius - q.xy().norm()).min(length / 2.0 - q.z.abs()).max(0.0),
        other => panic!("forge_hand has spheres and cylinders only, got {other:?}"),
    }
}

/// Points about `step` apart on a sphere or a z-axis cylinder's surface (element frame).
fn primitive_surface(solid: &contactforge_stages::hand::collision::Solid, step: f64) -> Vec<Vector3<f64>> {
    use contactforge_stages::hand::collision::Solid;
    let mut out = Vec::new();
    match solid {
        Solid::Sphere(r) => {
            let n = (4.0 * std::f64::consts::PI * r * r / (step * step)) as usize;
            let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
            for i in 0..n {
                let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
                let rho = (1.0 - z * z).sqrt();
                out.push(Vector3::new(rho * (golden * i as f64).cos(), rho * (golden * i as f64).sin(), z) * *r);
            }
        }
        Solid::Cylinder { radius, length } => {
            let around = (std::f64::consts::TAU * radius / step).ceil() as usize;
            let along = (length / step).ceil() as usize;
            for a in 0..around {
                let t = std::f64::consts::TAU * a as f64 / around as f64;
                for k in 0..=along {
                    out.push(Vector3::new(radius * t.cos(), radius * t.sin(), -length / 2.0 + length * k as f64 / along as f64));
                }
            }
            let rings = (radius / step).ceil() as usize;
            for ring in 1..=rings {
                let rr = radius * ring as f64 / rings as f64;
                let m = (std::f64::consts::TAU * rr / step).ceil() as usize;
                for a in 0..m {
                    let t = std::f64::consts::TAU * a as f64 / m as f64;
                    for z in [-length / 2.0, length / 2.0] {
                        out.push(Vector3::new(rr * t.cos(), rr * t.sin(), z));
                    }
                }
            }
        }
        other => panic!("unexpected {other:?}"),
    }
    out
}

#[test]
fn exact_depth_matches_a_dense_brute_force_on_thin_plates() {
    // Thin plates (2.5 mm x 3 cm x 3 cm) at random angles cut into fingertip 0's sphere and its
    // distal cylinder. The true deepest penetration, both ways, comes from 0.1 mm samples of the
    // analytic surfaces and closed-form distances (no parry, no probes): the exact judge must
    // agree within 0.1 mm.
    use contactforge_stages::rigid::exact::object_depth;
    let hand = forge_hand();
    let world = hand.poses(&hand.rest);
    let all: Vec<usize> = (0..hand.kin.links.len()).collect();
    let tip = hand.tip_position(&world, 0);
    let r = hand.tips[0].radius;
    let h = Vector3::new(0.015, 0.015, 0.00125);
    let mut rng = seed::rng(21);
    let step = 1e-4;
    let plate_surface: Vec<Vector3<f64>> = {
        let mut pts = Vec::new();
        let n = (2.0 * h.x / step) as i64;
        for i in 0..=n {
            for j in 0..=n {
                let (x, y) = (-h.x + i as f64 * step, -h.y + j as f64 * step);
                pts.push(Vector3::new(x, y, h.z));
                pts.push(Vector3::new(x, y, -h.z));
            }
        }
        let m = (2.0 * h.z / step) as i64;
        for i in 0..=n {
            for k in 0..=m {
                let (t, z) = (-h.x + i as f64 * step, -h.z + k as f64 * step);
                for p in [Vector3::new(t, h.y, z), Vector3::new(t, -h.y, z), Vector3::new(h.x, t, z), Vector3::new(-h.x, t, z)] {
                    pts.push(p);
                }
            }
        }
        pts
    };
    for trial in 0..8 {
        let rotation = nalgebra::UnitQuaternion::from_euler_angles(
            rng.random_range(-3.1..3.1),
            rng.random_range(-1.5..1.5),
            rng.random_range(-3.1..3.1),
        );
        let dir = Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(0.2..1.0)).normalize();
        let centre = tip + dir * (r + h.z - rng.random_range(0.3e-3..2.5e-3));
        let plate = nalgebra::Isometry3::from_parts(nalgebra::Translation3::from(centre.coords), rotation);
        let base = box_mesh([2.0 * h.x, 2.0 * h.y, 2.0 * h.z]);
        let mesh = contactforge_stages::TriMesh::new(
            base.vertices
                .iter()
                .map(|v| {
                    let p = plate * Point3::from(*v);
                    [p.x, p.y, p.z]
                })
                .collect(),
            base.faces.clone(),
        );
        let scene = scene_of(&mesh);
        let exact = object_depth(&scene, &hand, &world, &all);
        let mut truth: f64 = 0.0;
        for e in &hand.exact.elements {
            let w = world[e.link] * e.origin;
            if (w.translation.vector - centre.coords).norm() > 0.08 {
                continue;
            }
            for p in primitive_surface(&e.solid, step) {
                let q = plate.inverse() * (w * Point3::from(p));
                truth = truth.max(-box_sdf(&q.coords, &h));
            }
            for p in &plate_surface {
                let q = w.inverse() * (plate * Point3::from(*p));
                truth = truth.max(primitive_depth(&e.solid, &q.coords));
            }
        }
        println!("plate {trial}: exact {:.3} mm, dense brute force {:.3} mm", exact * 1e3, truth * 1e3);
        assert!((exact - truth).abs() < 1e-4, "plate {trial}: exact {:.3} mm, true {:.3} mm", exact * 1e3, truth * 1e3);
    }
}

#[test]
fn crossing_plates_are_judged_by_how_far_they_must_move_apart() {
    // Two 2 mm plates crossing like a plus sign in one plane: no point of either is deeper than
    // 1 mm inside the other, but they must move 2 mm apart (along their thickness) to separate,
    // which is what a penetration-depth checker (python-fcl) reports. The plates hang on two
    // joints (a lift and a turn) so they are not adjacent; at rest they are 5 cm apart.
    let urdf = r#"<robot name="plates">
      <link name="base"><collision><geometry><box size="0.06 0.01 0.002"/></geometry></collision></link>
      <link name="lift"/>
      <link name="plate"><collision><geometry><box size="0.06 0.01 0.002"/></geometry></collision></link>
      <link name="tip"/>
      <joint name="up" type="prismatic"><parent link="base"/><child link="lift"/><axis xyz="0 0 1"/><limit lower="0" upper="0.05" effort="1" velocity="1"/></joint>
      <joint name="turn" type="revolute"><parent link="lift"/><child link="plate"/><axis xyz="0 0 1"/><limit lower="0" upper="1.6" effort="1" velocity="1"/></joint>
      <joint name="to_tip" type="fixed"><parent link="plate"/><child link="tip"/><origin xyz="0.03 0 0"/></joint>
    </robot>"#;
    let spec: HandSpec = toml::from_str(
        "name = \"plates\"\nurdf = \"plates.urdf\"\npalm_link = \"base\"\napproach = [0.0, 0.0, 1.0]\nbackoff = [0.05, 0.1]\n\
         fingertips = [{ link = \"tip\", radius = 0.005 }]\n[rest]\nup = 0.05\nturn = 0.0\n",
    )
    .unwrap();
    let robot = urdf_rs::read_from_string(urdf).unwrap();
    let geometry = geometry::from_urdf(&robot, &mut |f: &str| Err(format!("no mesh files expected, got {f}"))).unwrap();
    let hand = HandModel::build(&spec, robot, &geometry, 1).unwrap();
    let (base, plate) = (hand.kin.link("base").unwrap(), hand.kin.link("plate").unwrap());
    assert!(hand.exact.checked.contains(&(base.min(plate), base.max(plate))), "the plates must be checked against each other");
    let crossed = hand.poses(&[0.0, std::f64::consts::FRAC_PI_2]);
    let depth = hand.exact.pair_depth(&crossed, base, plate);
    assert!((depth - 2e-3).abs() < 1e-5, "crossed plates overlap by 2 mm, measured {:.3} mm", depth * 1e3);
    assert!(hand.self_collides(&crossed));
    // Lifted by 1.5 mm they overlap by 0.5 mm, and 2.5 mm clears them.
    for (lift, want) in [(1.5e-3, 0.5e-3), (2.5e-3, 0.0)] {
        let d = hand.exact.pair_depth(&hand.poses(&[lift, std::f64::consts::FRAC_PI_2]), base, plate);
        assert!((d - want).abs() < 1e-5, "lifted {:.1} mm: overlap {:.3} mm, expected {:.3} mm", lift * 1e3, d * 1e3, want * 1e3);
    }
}

#[test]
fn leap_hand_links_crossing_edge_to_edge_between_probes_are_caught() {
    // Two labels of a stress run that our judge passed and the independent checker
    // (python-fcl on the URDF meshes) did not: hull edges crossing with no probe of either
    // link inside the other. python-fcl's penetration depths: 1.28 and 1.14 mm.
    let Some(hand) = leap_hand_with_meshes() else {
        eprintln!("skipped: ../shared/assets is not present");
        return;
    };
    let cases: [(&str, &str, f64, [f64; 16]); 2] = [
        (
            "pip",
            "dip_2",
            1.28e-3,
            [
                0.0,
                0.0,
                0.0,
                0.0,
                -0.9354764534918322,
                0.405394455890769,
                0.4821041085525551,
                0.2875751710398719,
                -0.46045315461838376,
                0.06262363804631313,
                0.8680174520920448,
                0.9233327661954757,
                1.6997789894345334,
                0.1200272975378878,
                1.6208756012585581,
                -0.2906494836743556,
            ],
        ),
        (
            "dip",
            "mcp_joint_2",
            1.14e-3,
            [
                0.7342552899685021,
                0.09197315773293796,
                1.4415307036096336,
                0.5977646574602956,
                0.7849373753878934,
                0.5437689259925371,
                0.15254641728319007,
                0.6776522399936921,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
                0.0,
            ],
        ),
    ];
    for (a, b, fcl, q) in cases {
        let poses = hand.poses(&q);
        let (la, lb) = (hand.kin.link(a).unwrap(), hand.kin.link(b).unwrap());
        let depth = hand.exact.pair_depth(&poses, la, lb);
        assert!((depth - fcl).abs() < 0.05e-3, "{a}-{b}: {:.3} mm, python-fcl {:.2} mm", depth * 1e3, fcl * 1e3);
        assert!(hand.self_collides(&poses), "{a}-{b} at {:.2} mm is not rejected", depth * 1e3);
    }
}

/// leap_hand from the shared assets with its real collision meshes; `None` without them.
fn leap_hand_with_meshes() -> Option<HandModel> {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("../shared/assets/hands/leap_hand");
    let urdf = std::fs::read_to_string(dir.join("robot.urdf")).ok()?;
    let spec: HandSpec = toml::from_str(&std::fs::read_to_string(root.join("manifests/hands/leap_hand.toml")).unwrap()).unwrap();
    let robot = urdf_rs::read_from_string(&urdf).unwrap();
    let geometry = geometry::from_urdf(&robot, &mut |f: &str| Ok(obj(&dir.join(f)))).unwrap();
    Some(HandModel::build(&spec, robot, &geometry, 1).unwrap())
}

/// Where a free rigid body goes under a constant force and torque (world frame, about its centre
/// of mass) from rest: Euler's equations with the inertia turning with the body, integrated here
/// with classical RK4 on (R, L) in many small steps (no rapier, no motion model of ours).
fn integrate(
    mass: f64,
    inertia: &nalgebra::Matrix3<f64>,
    force: &Vector3<f64>,
    torque: &Vector3<f64>,
    dt: f64,
) -> (Vector3<f64>, nalgebra::Matrix3<f64>) {
    use nalgebra::Matrix3;
    let inverse = inertia.try_inverse().unwrap();
    // State: rotation R and angular momentum L = torque * t (constant torque, from rest).
    let rate = |r: &Matrix3<f64>, l: &Vector3<f64>| {
        let omega = r * inverse * r.transpose() * l;
        omega.cross_matrix() * r
    };
    let steps = 2000;
    let h = dt / steps as f64;
    let mut r = Matrix3::identity();
    for k in 0..steps {
        let t = k as f64 * h;
        let l = |s: f64| torque * s;
        let k1 = rate(&r, &l(t));
        let k2 = rate(&(r + k1 * (h / 2.0)), &l(t + h / 2.0));
        let k3 = rate(&(r + k2 * (h / 2.0)), &l(t + h / 2.0));
        let k4 = rate(&(r + k3 * h), &l(t + h));
        r += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
    }
    (force / mass * dt * dt / 2.0, r)
}

#[test]
fn label_motions_are_what_a_free_body_does_under_their_wrench_even_for_a_lopsided_body() {
    // A long, thin, light bar: pushes off its long axis turn it fast, and its inertia, which
    // turns with it, takes the real motion away from a fixed-inertia model within the horizon.
    let hand = forge_hand();
    let params = LabelParams { examples: 24, ..Default::default() };
    // Turned off the axes, so its inertia has products as a scanned object's does.
    let turn = nalgebra::Rotation3::from_euler_angles(0.5, 0.3, 0.8);
    let mut mesh = box_mesh([0.16, 0.02, 0.012]);
    mesh.vertices = mesh.vertices.iter().map(|v| (turn * Point3::from(*v)).coords.into()).collect();
    let cloud = surface::sample(&mesh, &CloudParams::default(), 5);
    let reg = regions::regions(&cloud.points, &cloud.normals, 32, 6);
    let mp = mass::mass_properties(&mesh);
    let density = 300.0;
    let inertia = mp.inertia_unit_density.map(|r| r.map(|x| x * density));
    let scene = Scene::new(&mesh, &cloud.points, &cloud.normals, &reg, mp.volume * density, inertia, params.reach + 0.01).unwrap();
    let (examples, stats) = generate(&scene, &HandContext::new(&hand, &params), &params, &mut seed::rng(3));
    assert!(examples.len() >= 8, "only {} examples: {stats:?}", examples.len());
    let inertia = nalgebra::Matrix3::from_fn(|r, c| inertia[r][c]);
    let mut worst: f64 = 0.0;
    for e in &examples {
        let force = Vector3::from_row_slice(&e.wrench[..3]);
        let torque = Vector3::from_row_slice(&e.wrench[3..]);
        let (shift, turn) = integrate(scene.mass, &inertia, &force, &torque, e.dt);
        let motion = forces::Motion { translation: Vector3::from(e.translation), rotation: Vector3::from(e.rotation) };
        let mean = scene.points.iter().map(|p| (motion.apply(p) - (turn * p + shift)).norm()).sum::<f64>() / scene.points.len() as f64;
        worst = worst.max(mean);
        assert!(mean <= 1e-3, "label's target {:.2} mm (mean) from the free body's motion over {:.3} s", mean * 1e3, e.dt);
    }
    println!("{} labels, worst mean distance to the free body's motion {:.3} mm", examples.len(), worst * 1e3);
}
