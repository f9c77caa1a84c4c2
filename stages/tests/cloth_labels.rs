//! Cloth labels: garments fall flat, drags and folds move their grasp points where planned, the
//! label fields agree with each other, and a seed gives the same bytes on any thread count.

use contactforge_stages::cloth::garment::{outline_mesh, prepare, GarmentParams, Outline};
use contactforge_stages::cloth::labels::{generate, ClothLabels, ClothParams, Garment, Motion};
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
        // Where the grasp went, the cloth went: after the release it lands below the released
        // grasp, so horizontally the grasp point moved by the grasp motion (within a fraction of
        // the size: the cloth slides a little and the grasped vertex is near, not on, the point).
        for (k, &g) in e.grasp_points.iter().enumerate() {
            let moved = v(e.target[g as usize]) - v(e.initial[g as usize]);
            let planned = v(e.grasp_motion[k]);
            let miss = V3::new(moved.x - planned.x, 0.0, moved.z - planned.z).norm();
            println!("example {} {:?}: grasp moved {:.2}, planned {:.2}, miss {miss:.2}", e.index, e.motion, moved.norm(), planned.norm());
            assert!(miss < 0.2 * garment.size, "example {}: grasp point missed by {miss}", e.index);
            misses.push(miss);
        }
        // Folds carry the grasp across the fold line: it travels further than drags lift.
        if e.motion == Motion::Fold {
            assert!(v(e.grasp_motion[0]).norm() > 0.1 * garment.size);
        }
    }
    let mean = misses.iter().sum::<f64>() / misses.len() as f64;
    assert!(mean < 0.08 * garment.size, "grasp points land {mean:.2} du from where they were put, on average");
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
