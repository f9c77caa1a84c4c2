//! The 3D deformable label stage: bodies, pushes, recorded failures, determinism.

use contactforge_stages::hand::shapes;
use contactforge_stages::mpm::labels::{body, generate, rope_mesh, MpmParams, MAX_PUSH_SPEED_LIMIT};
use contactforge_stages::mpm::{Material, MpmError, Settings, Simulation, Vec3};

fn small() -> MpmParams {
    MpmParams {
        particles: 3000,
        examples: 4,
        materials: 2,
        points: 512,
        clusters: 24,
        horizon: 0.15,
        settle_time: 0.1,
        ..MpmParams::default()
    }
}

#[test]
fn pushed_cluster_moves_and_labels_are_consistent() {
    let params = small();
    let b = body(&shapes::sphere(0.5), &params, 3).unwrap();
    assert!((b.positions.len() as f64 - 3000.0).abs() < 300.0, "{} particles", b.positions.len());
    let labels = generate(&b, &params, 11);
    assert!(labels.failures.is_empty(), "{:?}", labels.failures);
    assert_eq!(labels.examples.len(), 4);
    let ground = params.ground();
    let dx = 1.0 / params.grid as f64;
    for x in &labels.examples {
        let hot: Vec<usize> = (0..x.heatmap.len()).filter(|&i| x.heatmap[i] > 0.0).collect();
        assert!(!hot.is_empty() && x.pushed_particles > 0);
        // The force map spreads exactly the applied force over the hot points.
        let total: [f64; 3] = std::array::from_fn(|a| x.force_map.iter().map(|f| f[a] as f64).sum());
        for a in 0..3 {
            assert!((total[a] - x.force[a]).abs() < 1e-4 * x.force.iter().map(|f| f.abs()).sum::<f64>());
        }
        let moved = |i: usize| (0..3).map(|a| (x.target[i][a] - x.initial[i][a]).powi(2)).sum::<f32>().sqrt();
        let hot_motion = hot.iter().map(|&i| moved(i)).sum::<f32>() / hot.len() as f32;
        assert!(hot_motion > 1e-4, "pushed points moved only {hot_motion}");
        for p in x.initial.iter().chain(&x.target) {
            assert!(p[1] as f64 > ground - 0.5 * dx, "a tracked point sank to {} (ground {ground})", p[1]);
        }
        // The push leans into the surface: within the cone around the inward normal.
        let inward: [f64; 3] = std::array::from_fn(|a| hot.iter().map(|&i| b.normals[i][a] as f64).sum());
        let norm = |v: [f64; 3]| v.iter().map(|c| c * c).sum::<f64>().sqrt();
        let cos = (0..3).map(|a| inward[a] * x.force[a]).sum::<f64>() / (norm(inward) * norm(x.force));
        assert!(cos >= params.push_cone_deg.to_radians().cos() - 1e-9, "push {:?} leaves the cone (cos {cos})", x.force);
    }
}

#[test]
fn thread_count_does_not_change_labels() {
    let params = MpmParams { examples: 2, materials: 1, ..small() };
    let b = body(&rope_mesh(1.8, 0.12), &params, 5).unwrap();
    let run = |threads| rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| generate(&b, &params, 9));
    assert_eq!(run(1), run(2));
}

#[test]
fn violent_push_ends_the_example_with_a_reason() {
    let params = MpmParams { examples: 2, materials: 1, push_strain: [1e6, 1e6], max_push_speed: MAX_PUSH_SPEED_LIMIT, ..small() };
    let b = body(&shapes::sphere(0.5), &params, 3).unwrap();
    let labels = generate(&b, &params, 2);
    assert_eq!(labels.failures.len(), 2, "{:?}", labels.failures);
    assert!(
        labels.failures.iter().all(|(_, r)| r.contains("pushing") && (r.contains("cell per step") || r.contains("non-finite"))),
        "{:?}",
        labels.failures
    );
}

#[test]
fn time_step_beyond_cfl_is_refused() {
    let material = Material { youngs: 5e3, poisson: 0.2, density: 1.0, yield_stress: None };
    let mut sim = Simulation::new(&[Vec3::new(0.5, 0.5, 0.5)], 1e-6, material, Settings::default()).unwrap();
    let limit = material.max_dt(1.0 / 64.0, 1.0);
    assert!(sim.dt as f64 <= limit);
    assert!(sim.set_dt(0.5 * limit).is_ok());
    let err = sim.set_dt(2.0 * limit).unwrap_err();
    assert!(matches!(err, MpmError::Setup(ref why) if why.contains("CFL")), "{err}");
    let bad = Material { poisson: 0.5, ..material };
    let err = Simulation::new(&[Vec3::new(0.5, 0.5, 0.5)], 1e-6, bad, Settings::default()).err().expect("refused");
    assert!(matches!(err, MpmError::Param(ref p) if p.key == "poisson"), "{err}");
}

#[test]
fn a_stiff_body_is_pushed_no_faster_than_the_speed_cap() {
    // E 5000: the strain-proportional force alone would give the body several m/s.
    let stiff = MpmParams { examples: 2, materials: 1, youngs: [5e3, 5e3], plastic_fraction: 0.0, ..small() };
    let b = body(&shapes::sphere(0.5), &stiff, 3).unwrap();
    let mass = b.positions.len() as f64 * b.particle_volume * stiff.density;
    let capped = generate(&b, &stiff, 4);
    let free = generate(&b, &MpmParams { max_push_speed: MAX_PUSH_SPEED_LIMIT, ..stiff.clone() }, 4);
    assert!(capped.failures.is_empty() && free.failures.is_empty(), "{:?} {:?}", capped.failures, free.failures);
    let norm = |f: [f64; 3]| f.iter().map(|c| c * c).sum::<f64>().sqrt();
    let centroid_shift = |x: &contactforge_stages::mpm::labels::MpmExample| {
        let n = x.initial.len() as f64;
        let d: [f64; 3] = std::array::from_fn(|a| x.target.iter().zip(&x.initial).map(|(t, i)| (t[a] - i[a]) as f64).sum::<f64>() / n);
        norm(d)
    };
    let mut capped_pushes = 0;
    for (c, f) in capped.examples.iter().zip(&free.examples) {
        // A half sine of peak F over T carries the impulse 2 F T / pi; the table holds the
        // downward part of it.
        let movable = |x: &contactforge_stages::mpm::labels::MpmExample| {
            let f = x.force;
            let part = (f[0] * f[0] + f[1].max(0.0).powi(2) + f[2] * f[2]).sqrt();
            2.0 * part * x.push_duration / std::f64::consts::PI / mass
        };
        assert!(movable(c) <= stiff.max_push_speed * (1.0 + 1e-9), "the push gives the body {} m/s", movable(c));
        // Same draws, so the same direction; only the magnitude is scaled down, and only
        // where the uncapped push would exceed the cap.
        let cos = (0..3).map(|a| c.force[a] * f.force[a]).sum::<f64>() / (norm(c.force) * norm(f.force));
        assert!(cos > 1.0 - 1e-9, "the cap turned the push (cos {cos})");
        if movable(f) > stiff.max_push_speed * (1.0 + 1e-9) {
            capped_pushes += 1;
            assert!((movable(c) / stiff.max_push_speed - 1.0).abs() < 1e-6, "capped at {} m/s", movable(c));
            assert!(centroid_shift(c) < centroid_shift(f), "capped {} vs free {}", centroid_shift(c), centroid_shift(f));
        } else {
            assert!((norm(c.force) / norm(f.force) - 1.0).abs() < 1e-9, "a push under the cap was scaled");
        }
    }
    assert!(capped_pushes > 0, "no push reached the cap: the test does not test it");
}
