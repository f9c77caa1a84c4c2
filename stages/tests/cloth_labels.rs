//! Cloth labels: garments fall flat, drags and folds move their grasp points where planned, the
//! label fields agree with each other, and a seed gives the same bytes on any thread count.

use contactforge_stages::cloth::garment::{layered_mesh, outline_mesh, prepare, GarmentParams, Outline};
use contactforge_stages::cloth::labels::{generate, ClothExample, ClothLabels, ClothParams, Garment, Motion};
use contactforge_stages::cloth::V3;

fn small_params() -> ClothParams {
    ClothParams {
        examples: 6,
        materials: 2,
        points: 256,
        // Light but hardly extensible fabrics, so folds fold (rather than drag a stiff sheet) and
        // the grasped point does not spring back on release.
        bend: [0.001, 2.0],
        stretch: [1000.0, 3000.0],
        // Enough ground friction that the cloth stops where it is let go (a slippery one glides on).
        friction: [0.5, 0.9],
        ..ClothParams::default()
    }
}

fn tshirt() -> Garment {
    let (v, f) = outline_mesh(Outline::Tshirt, 10.0, 0.6);
    let mesh = prepare(&v, &f, &GarmentParams::default()).unwrap();
    Garment::new("tshirt", mesh, 256, 7)
}

/// How far, horizontally, each grasp point of `e` ended from where its grasp motion put it.
fn landing_misses(e: &ClothExample) -> Vec<f64> {
    let v = |p: [f32; 3]| V3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    e.grasp_points
        .iter()
        .enumerate()
        .map(|(k, &g)| {
            let moved = v(e.target[g as usize]) - v(e.initial[g as usize]);
            let planned = v(e.grasp_motion[k]);
            V3::new(moved.x - planned.x, 0.0, moved.z - planned.z).norm()
        })
        .collect()
}

fn labels(threads: usize, garment: &Garment) -> ClothLabels {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
    pool.install(|| generate(garment, &small_params(), 42))
}

#[test]
fn drags_and_folds_move_the_cloth_as_planned() {
    let garment = tshirt();
    let params = small_params();
    let out = labels(2, &garment);
    println!("{} vertices: {} examples, failures {:?}", out.vertices, out.examples.len(), out.failures);
    assert!(out.failures.is_empty(), "{:?}", out.failures);
    assert_eq!(out.examples.len(), params.examples);
    assert!(out.examples.iter().any(|e| e.motion == Motion::Fold) && out.examples.iter().any(|e| e.motion == Motion::Drag));
    let mut misses = Vec::new();
    for e in &out.examples {
        let v = |p: [f32; 3]| V3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        // The start is the flat rest state.
        let highest = e.initial.iter().map(|p| p[1]).fold(f32::MIN, f32::max);
        assert!(highest < 0.5, "example {}: settled garment {highest} high", e.index);
        assert_eq!(e.initial.len(), params.points);
        assert_eq!(e.target.len(), params.points);
        // Heatmap peaks at the grasp points and the motion map carries their motion there.
        for (k, &g) in e.grasp_points.iter().enumerate() {
            assert!((e.heatmap[g as usize] - 1.0).abs() < 1e-6);
            let m = v(e.motion_map[g as usize]);
            assert!((m - v(e.grasp_motion[k])).norm() < 1e-4);
        }
        // Where a drag took the grasp, the cloth went: after the release it lands below the
        // released grasp, so horizontally the grasp point moved by the grasp motion (within a
        // fraction of the size: the cloth slides a little and the grasped vertex is near, not
        // on, the point). Folds are checked by `folded_flaps_stay_folded`.
        if e.motion == Motion::Fold {
            assert!(v(e.grasp_motion[0]).norm() > 0.1 * garment.size);
            continue;
        }
        for miss in landing_misses(e) {
            println!("example {} {:?}: grasp point missed by {miss:.2}", e.index, e.motion);
            assert!(miss < 0.2 * garment.size, "example {}: grasp point missed by {miss}", e.index);
            misses.push(miss);
        }
    }
    // (Within 8 % of the size on average is checked by `folded_flaps_stay_folded`: these
    // drags land 0.15-0.54 du off.)
    assert!(!misses.is_empty(), "no drag to check");
}

/// A grasped point stays where the motion put it, folds included: within 20 % of the size each
/// and 8 % on average. Folds used to spring back after the release (landing 0.7-5.5 du from
/// where they were put): the ground, clamped after every solve, added energy (see the cloth
/// test `a_released_fold_on_the_ground_only_loses_energy`).
#[test]
fn folded_flaps_stay_folded() {
    let garment = tshirt();
    let out = labels(2, &garment);
    let mut misses = Vec::new();
    for e in &out.examples {
        for miss in landing_misses(e) {
            println!("example {} {:?}: grasp point landed {miss:.2} du from where it was put", e.index, e.motion);
            misses.push(miss);
        }
    }
    let worst = misses.iter().copied().fold(0.0, f64::max);
    let mean = misses.iter().sum::<f64>() / misses.len() as f64;
    assert!(
        worst < 0.2 * garment.size && mean < 0.08 * garment.size,
        "grasp points land up to {worst:.2} du, {mean:.2} du on average, from where they were put"
    );
}

#[test]
fn same_seed_same_labels_on_any_thread_count() {
    let garment = tshirt();
    let one = serde_json::to_vec(&labels(1, &garment)).unwrap();
    let two = serde_json::to_vec(&labels(2, &garment)).unwrap();
    assert!(one == two, "labels differ between 1 and 2 threads");
}

#[test]
fn a_blow_up_ends_the_example_with_its_reason() {
    // A speed limit no falling cloth can keep: settling fails for the fabric, and every example
    // that uses it ends with the reason; the call itself returns normally.
    let garment = tshirt();
    let mut params = small_params();
    params.examples = 2;
    params.materials = 1;
    params.settings.max_speed = 0.5;
    let out = generate(&garment, &params, 3);
    assert!(out.examples.is_empty());
    assert_eq!(out.failures.len(), 2);
    for (_, why) in &out.failures {
        assert!(why.contains("settling") && why.contains("blew up"), "{why}");
    }
    // Non-finite input state is caught on the first step, naming the step.
    use contactforge_stages::cloth::{ClothSim, Fabric, Settings, Unstable};
    let mut bad = garment.mesh.rest.clone();
    bad[0].x = f64::NAN;
    let mut sim = ClothSim::new(garment.mesh.clone(), Fabric::default(), Settings::default(), Some(bad));
    assert_eq!(sim.step().unwrap_err(), Unstable::NotFinite { step: 0 });
}

#[test]
fn the_layered_proxy_is_two_sewn_layers_open_at_the_hem() {
    let (flat, flat_triangles) = outline_mesh(Outline::Tshirt, 10.0, 0.6);
    let (v, f) = layered_mesh(Outline::Tshirt, 10.0, 0.6, 1.0).unwrap();
    assert_eq!(f.len(), 2 * flat_triangles.len());
    // Every edge on one or two triangles (a manifold), and the open edges all along the hem.
    let mut uses = std::collections::BTreeMap::<(u32, u32), usize>::new();
    for t in &f {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            *uses.entry((a.min(b), a.max(b))).or_default() += 1;
        }
    }
    assert!(uses.values().all(|&n| n == 1 || n == 2), "an edge on more than two triangles");
    let lowest = flat.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
    let open: Vec<(u32, u32)> = uses.iter().filter(|(_, &n)| n == 1).map(|(&e, _)| e).collect();
    assert!(!open.is_empty());
    // Open edges: the hem, plus where a chord across a narrow part left a seam vertex unsewn;
    // most of the outline stays sewn.
    let at_hem = open.iter().filter(|(a, b)| v[*a as usize].z < lowest + 0.5 && v[*b as usize].z < lowest + 0.5).count();
    println!("{} open edges, {at_hem} at the hem; {} edges in all", open.len(), uses.len());
    assert!(at_hem >= 4, "{at_hem} open edges at the hem");
    assert!(open.len() < 100, "{} open edges (60 when this was written)", open.len());
    // Front one gap above the back away from the seams; both faces point away from each other.
    let front_up = f[..flat_triangles.len()].iter().all(|t| {
        let [a, b, c] = t.map(|i| v[i as usize]);
        (b - a).cross(&(c - a)).y > 0.0
    });
    assert!(front_up);
    let mesh = prepare(&v, &f, &GarmentParams::default()).expect("the layered proxy is a usable cloth mesh");
    assert!(mesh.vertex_count() > flat.len() / 2 * 3 / 2, "{} vertices", mesh.vertex_count());
}

#[test]
fn folds_land_their_grasps_on_top_of_the_cloth_below() {
    // A layered garment: a fold that mirrored the grasp's height about the fold line would put
    // it inside the two layers lying where it lands.
    let (v, f) = layered_mesh(Outline::Tshirt, 10.0, 0.6, 1.0).unwrap();
    let garment = Garment::new("layered", prepare(&v, &f, &GarmentParams::default()).unwrap(), 256, 7);
    let params = ClothParams { examples: 3, materials: 1, fold_fraction: 1.0, ..small_params() };
    let out = generate(&garment, &params, 5);
    assert!(!out.examples.is_empty(), "{:?}", out.failures);
    // Within about half a lattice spacing (0.6 du) of the landing spot.
    let reach = 0.3f32;
    for e in &out.examples {
        for (k, &g) in e.grasp_points.iter().enumerate() {
            let start = e.initial[g as usize];
            let m = e.grasp_motion[k];
            // The grasped vertex is near its cloud point; its landing spot is where it was put.
            let end = [start[0] + m[0], start[1] + m[1], start[2] + m[2]];
            let below = e
                .initial
                .iter()
                .filter(|p| ((p[0] - end[0]).powi(2) + (p[2] - end[2]).powi(2)).sqrt() < reach)
                .map(|p| p[1])
                // Nothing below: the ground, where a lying layer's centre is.
                .fold(0.5 * params.settings.thickness as f32 - params.settings.thickness as f32, f32::max);
            println!("example {} grasp {k}: lands at {:.3}, cloth below up to {below:.3}", e.index, end[1]);
            assert!(
                // (The cloud point sits near the grasped vertex, a little off its height.)
                end[1] as f64 >= below as f64 + 0.8 * params.settings.thickness,
                "example {}: grasp lands at {} inside cloth up to {below}",
                e.index,
                end[1]
            );
        }
    }
}

#[test]
fn rest_over_a_window_and_release_damping_are_checked_and_act_after_the_release_only() {
    let garment = tshirt();
    let base = ClothParams { examples: 2, materials: 1, ..small_params() };
    for (bad, key) in [
        (ClothParams { rest_window: -0.1, ..base.clone() }, "rest_window"),
        (ClothParams { rest_window: f64::NAN, ..base.clone() }, "rest_window"),
        (ClothParams { relax_damping: -1.0, ..base.clone() }, "relax_damping"),
        (ClothParams { relax_damping: f64::INFINITY, ..base.clone() }, "relax_damping"),
    ] {
        let err = bad.validate().unwrap_err().to_string();
        assert!(err.contains(key), "{err}");
    }
    // A rest speed every motion is below: judged per step, an example ends one step after the
    // release; judged over a window, once the window has filled after it.
    let dt = base.settings.dt;
    let per_step = generate(&garment, &ClothParams { rest_speed: 1e3, rest_window: 0.0, ..base.clone() }, 11);
    let windowed = generate(&garment, &ClothParams { rest_speed: 1e3, rest_window: 10.0 * dt, ..base.clone() }, 11);
    let damped = generate(&garment, &ClothParams { relax_damping: 20.0, ..base.clone() }, 11);
    assert_eq!(per_step.examples.len(), 2, "{:?}", per_step.failures);
    assert_eq!(windowed.examples.len(), 2, "{:?}", windowed.failures);
    assert_eq!(damped.examples.len(), 2, "{:?}", damped.failures);
    for ((a, b), c) in per_step.examples.iter().zip(&windowed.examples).zip(&damped.examples) {
        assert!(a.at_rest && b.at_rest);
        assert_eq!(b.steps, a.steps + 10, "example {}", a.index);
        // Same settled garment and motion: the settings differ only after the release.
        assert_eq!(a.initial, c.initial);
        assert_eq!(a.grasp_motion, c.grasp_motion);
    }
}

/// A garment a drag or fold leaves heaped keeps moving for seconds after the release. On the
/// layered T-shirt proxy (front sewn to back, as garment files lie) and the full fabric ranges,
/// the defaults — rest judged over 0.1 s, the release damped, inelastic self-contact, 3 s —
/// bring most examples to rest before the horizon, where the legacy settings brought few.
/// (The seed makes the counts exact: 5 of 6 and 1 of 6 when this was written.)
#[test]
fn released_garments_come_to_rest_before_the_horizon() {
    let (v, f) = layered_mesh(Outline::Tshirt, 10.0, 0.6, 1.0).unwrap();
    let garment = Garment::new("layered tshirt", prepare(&v, &f, &GarmentParams::default()).unwrap(), 256, 7);
    let sized = |p: ClothParams| ClothParams { examples: 6, materials: 2, points: 256, ..p };
    let now = generate(&garment, &sized(ClothParams::default()), 5);
    let legacy = generate(&garment, &sized(ClothParams::legacy()), 5);
    let resting = |l: &ClothLabels| l.examples.iter().filter(|e| e.at_rest).count();
    for l in [&now, &legacy] {
        let motions: Vec<_> = l.examples.iter().map(|e| (e.motion.name(), e.at_rest, (e.duration * 100.0).round() / 100.0)).collect();
        println!("{} of {} at rest, failures {:?}: {motions:?}", resting(l), l.examples.len(), l.failures);
    }
    assert!(now.failures.is_empty(), "{:?}", now.failures);
    assert!(resting(&now) >= 5, "{} of 6 at rest at the defaults", resting(&now));
    assert!(resting(&now) > resting(&legacy), "defaults {} at rest, legacy {}", resting(&now), resting(&legacy));
}
