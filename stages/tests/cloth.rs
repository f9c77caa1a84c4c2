//! Physical checks of the cloth simulator: hanging, dropping, friction on a slope, folding onto
//! itself without passing through, deterministic bytes.

use contactforge_stages::cloth::garment::grid_sheet;
use contactforge_stages::cloth::{ClothMesh, ClothSim, Fabric, Plane, Settings, V3};

fn sheet(width: f64, depth: f64, cells_x: usize, cells_z: usize) -> ClothMesh {
    let (v, t) = grid_sheet(width, depth, cells_x, cells_z);
    ClothMesh::new(v, t).unwrap()
}

fn run(sim: &mut ClothSim, steps: usize, mut each: impl FnMut(&ClothSim)) {
    for _ in 0..steps {
        sim.step().unwrap();
        each(sim);
    }
}

#[test]
fn pinned_sheet_hangs_with_little_stretch() {
    let mesh = sheet(5.0, 5.0, 20, 20);
    let lifted: Vec<V3> = mesh.rest.iter().map(|p| p + V3::new(0.0, 10.0, 0.0)).collect();
    // Pin the edge at z = +2.5; the sheet swings down and hangs from it.
    let top: Vec<(usize, V3)> = lifted.iter().enumerate().filter(|(_, p)| p.z > 2.499).map(|(i, p)| (i, *p)).collect();
    let mut sim = ClothSim::new(mesh, Fabric::default(), Settings { damping: 0.5, ..Settings::default() }, Some(lifted));
    sim.attach(&top);
    let mut worst: f64 = 0.0;
    let steps = (3.0 / sim.settings.dt) as usize;
    let mut step = 0;
    run(&mut sim, steps, |s| {
        step += 1;
        if step > steps / 3 {
            worst = worst.max(s.max_edge_strain());
        }
    });
    let lowest = sim.x.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
    println!("max strain {worst:.4}, lowest point {lowest:.4}, kinetic {:.2e}", sim.kinetic_energy());
    assert!(worst < 0.05, "stretch {worst:.4} over 5 %");
    // It really hangs: the free edge is about a sheet length below the pinned one.
    assert!((lowest - 5.0).abs() < 0.3, "lowest point {lowest:.4}, expected about 5");
}

#[test]
fn dropped_sheet_lies_flat_without_entering_the_ground() {
    let mesh = sheet(4.0, 4.0, 16, 16);
    let tilt = nalgebra::Rotation3::from_axis_angle(&V3::x_axis(), 0.35);
    let start: Vec<V3> = mesh.rest.iter().map(|p| tilt * p + V3::new(0.0, 2.5, 0.0)).collect();
    let mut sim = ClothSim::new(mesh, Fabric::default(), Settings::default(), Some(start));
    let mut lowest = f64::INFINITY;
    let steps = (2.5 / sim.settings.dt) as usize;
    run(&mut sim, steps, |s| lowest = lowest.min(s.x.iter().map(|p| p.y).fold(f64::INFINITY, f64::min)));
    let highest = sim.x.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
    println!("lowest {lowest:.5}, highest at rest {highest:.5}, kinetic {:.2e}", sim.kinetic_energy());
    assert!(lowest >= 0.0, "a vertex went {lowest:.5} m into the ground");
    assert!(highest < 0.1, "not flat: a vertex rests {highest:.4} m up");
    assert!(sim.kinetic_energy() < 1e-6);
}

/// A sheet resting on a plane tilted by `angle` about z; returns how far its centre slid down the
/// slope in `seconds`.
fn slide(angle_deg: f64, friction: f64, seconds: f64) -> f64 {
    let mesh = sheet(3.0, 3.0, 12, 12);
    let angle = angle_deg.to_radians();
    let rot = nalgebra::Rotation3::from_axis_angle(&V3::z_axis(), angle);
    let normal = rot * V3::y();
    let settings = Settings { ground: Some(Plane { normal: normal.into(), offset: 0.0 }), self_collision: false, ..Settings::default() };
    let margin = 0.5 * settings.thickness;
    let start: Vec<V3> = mesh.rest.iter().map(|p| rot * p + normal * margin).collect();
    let centre = |x: &[V3]| x.iter().sum::<V3>() / x.len() as f64;
    let before = centre(&start);
    let mut sim = ClothSim::new(mesh, Fabric { friction, ..Fabric::default() }, settings, Some(start));
    let steps = (seconds / sim.settings.dt).round() as usize;
    run(&mut sim, steps, |_| {});
    let downhill = rot * -V3::x();
    (centre(&sim.x) - before).dot(&downhill)
}

#[test]
fn friction_holds_below_the_friction_angle_and_slides_above() {
    let mu: f64 = 0.5; // friction angle atan(0.5) = 26.6°
    let held = slide(20.0, mu, 1.0);
    let slid = slide(35.0, mu, 1.0);
    let a = 9.8 * (35f64.to_radians().sin() - mu * 35f64.to_radians().cos());
    let expected = 0.5 * a * 1.0 * 1.0;
    println!("20°: {held:.5} du, 35°: {slid:.4} du (Coulomb: {expected:.4} du)");
    assert!(held.abs() < 1e-3, "the sheet slid {held:.5} m below the friction angle");
    assert!((slid - expected).abs() < 0.1 * expected, "slid {slid:.4} m, Coulomb predicts {expected:.4} m");
}

/// Whether some vertex crossed some triangle it is not part of during the step from `a` to `b`:
/// the signed distance changes sign while the vertex projects inside the triangle both times.
fn crossings(mesh: &ClothMesh, a: &[V3], b: &[V3]) -> usize {
    let mut count = 0;
    for tri in &mesh.triangles {
        let side = |x: &[V3], v: usize| -> Option<f64> {
            let [p, q, r] = tri.map(|i| x[i as usize]);
            let n = (q - p).cross(&(r - p));
            let area2 = n.norm_squared();
            if area2 < 1e-30 {
                return None;
            }
            let d = x[v] - p;
            // Barycentric coordinates of the projection.
            let w1 = d.cross(&(r - p)).dot(&n) / area2;
            let w2 = (q - p).cross(&d).dot(&n) / area2;
            let inside = w1 >= 0.0 && w2 >= 0.0 && w1 + w2 <= 1.0;
            let dist = d.dot(&n) / area2.sqrt();
            (inside && dist.abs() < 0.2).then_some(dist)
        };
        for v in 0..a.len() {
            if tri.contains(&(v as u32)) {
                continue;
            }
            if let (Some(s0), Some(s1)) = (side(a, v), side(b, v)) {
                if s0 * s1 < 0.0 {
                    count += 1;
                }
            }
        }
    }
    count
}

#[test]
fn folded_sheet_never_passes_through_itself() {
    let mesh = sheet(4.0, 3.0, 16, 12);
    let settings = Settings::default();
    let (margin, thickness) = (0.5 * settings.thickness, settings.thickness);
    let start: Vec<V3> = mesh.rest.iter().map(|p| p + V3::new(0.0, margin, 0.0)).collect();
    let mut sim = ClothSim::new(mesh.clone(), Fabric { bend: 0.1, ..Fabric::default() }, settings, Some(start.clone()));
    // Grasp the edge at x = -0.2 and swing it over the fold line x = 0 onto the other half.
    let grasped: Vec<usize> = (0..start.len()).filter(|&i| start[i].x < -1.999).collect();
    let axis_height = margin + 0.5 * thickness;
    // A half circle about the fold line, pulled in by up to a quarter at the top so the swinging
    // half keeps some slack (a taut arc would drag the whole sheet instead of folding it).
    let pose = |phi: f64, p: V3| {
        let rel = V3::new(p.x, p.y - axis_height, 0.0) * (1.0 - 0.25 * phi.sin());
        let rot = nalgebra::Rotation3::from_axis_angle(&V3::z_axis(), -phi);
        let moved = rot * rel;
        V3::new(moved.x, moved.y + axis_height, p.z)
    };
    sim.attach(&grasped.iter().map(|&i| (i, start[i])).collect::<Vec<_>>());
    let fold_steps = (1.5 / sim.settings.dt) as usize;
    let settle_steps = (1.0 / sim.settings.dt) as usize;
    let mut crossed = 0;
    for step in 0..fold_steps + settle_steps {
        let u = ((step + 1) as f64 / fold_steps as f64).min(1.0);
        let s = 0.5 - 0.5 * (std::f64::consts::PI * u).cos(); // ease in and out
        let targets: Vec<(usize, V3)> = grasped.iter().map(|&i| (i, pose(std::f64::consts::PI * s, start[i]))).collect();
        sim.move_attachments(&targets);
        let before = sim.x.clone();
        sim.step().unwrap();
        crossed += crossings(&mesh, &before, &sim.x);
    }
    // The folded half lies above the bottom half, at least half a thickness up.
    // (Away from the crease, where the sheet bends from one layer into the other, and from the
    // outline: the grasped edge lands exactly over the bottom half's edge, and "over" a layer's
    // edge is decided by a hair.)
    let top: Vec<usize> = (0..start.len()).filter(|&i| start[i].x < -0.5 && start[i].x > -1.9 && start[i].z.abs() < 1.4).collect();
    let bottom: Vec<[u32; 3]> = mesh.triangles.iter().copied().filter(|t| t.iter().all(|&v| start[v as usize].x > 0.2)).collect();
    // Height of the bottom layer under a point, where the point lies over it.
    let under = |p: V3| -> Option<f64> {
        bottom.iter().find_map(|t| {
            let [a, b, c] = t.map(|v| sim.x[v as usize]);
            let (e1, e2, d) = (b - a, c - a, p - a);
            let det = e1.x * e2.z - e1.z * e2.x;
            let u = (d.x * e2.z - d.z * e2.x) / det;
            let w = (e1.x * d.z - e1.z * d.x) / det;
            (u >= 0.0 && w >= 0.0 && u + w <= 1.0).then(|| a.y + u * e1.y + w * e2.y)
        })
    };
    let layered: Vec<f64> = top.iter().filter_map(|&i| under(sim.x[i]).map(|h| sim.x[i].y - h)).collect();
    let over_bottom = layered.len();

    let lowest_top = layered.iter().copied().fold(f64::INFINITY, f64::min);
    println!("crossings {crossed}, smallest gap between the layers {lowest_top:.5}, {over_bottom}/{} over the bottom half", top.len());
    assert_eq!(crossed, 0, "vertices passed through the sheet");
    assert!(over_bottom * 10 >= top.len() * 8, "the sheet did not fold over");
    assert!(lowest_top > 0.5 * thickness, "folded layer only {lowest_top:.5} m above the bottom layer");
}

#[test]
fn same_start_same_bytes() {
    let go = || {
        let mesh = sheet(3.0, 3.0, 10, 10);
        let tilt = nalgebra::Rotation3::from_axis_angle(&V3::x_axis(), 0.5);
        let start: Vec<V3> = mesh.rest.iter().map(|p| tilt * p + V3::new(0.0, 1.5, 0.0)).collect();
        let mut sim = ClothSim::new(mesh, Fabric::default(), Settings::default(), Some(start));
        run(&mut sim, 90, |_| {});
        sim.x.iter().flat_map(|p| p.iter().flat_map(|c| c.to_le_bytes()).collect::<Vec<u8>>()).collect::<Vec<u8>>()
    };
    assert_eq!(go(), go());
}

#[test]
fn inelastic_self_contact_separates_overlapping_layers_without_launching_them() {
    // Two small sheets, the upper one a third of the thickness above the lower, no gravity and
    // no ground: self-collision pushes them a thickness apart within one step. With the contact
    // inelastic the push moves them but gives them no speed; without, they fly apart at
    // overlap / dt.
    let (mut v, mut t) = grid_sheet(2.0, 2.0, 8, 8);
    let n = v.len() as u32;
    let settings = Settings { gravity: [0.0; 3], ground: None, ..Settings::default() };
    let gap = settings.thickness / 3.0;
    // Apart at rest (pairs touching in the rest shape are not contacts), close at the start.
    v.extend(v.clone().into_iter().map(|p| p + V3::new(0.0, 1.0, 0.0)));
    t.extend(t.clone().into_iter().map(|f| f.map(|i| i + n)));
    let mesh = ClothMesh::new(v, t).unwrap();
    let upper: Vec<bool> = mesh.rest.iter().map(|p| p.y > 0.5).collect();
    let start: Vec<V3> = mesh.rest.iter().map(|p| if p.y > 0.5 { p - V3::new(0.0, 1.0 - gap, 0.0) } else { *p }).collect();
    let speeds = |inelastic: bool| {
        let mut sim = ClothSim::new(
            mesh.clone(),
            Fabric::default(),
            Settings { inelastic_self_contact: inelastic, ..settings.clone() },
            Some(start.clone()),
        );
        let stats = sim.step().unwrap();
        assert!(stats.self_contacts > 0);
        let mean_y = |top: bool| {
            let ys: Vec<f64> = sim.x.iter().zip(&upper).filter(|(_, &u)| u == top).map(|(p, _)| p.y).collect();
            ys.iter().sum::<f64>() / ys.len() as f64
        };
        let spread = mean_y(true) - mean_y(false);
        (sim.max_speed(), spread)
    };
    let (launched, apart_elastic) = speeds(false);
    let (kept, apart) = speeds(true);
    let overlap_speed = (settings.thickness - gap) / settings.dt;
    println!("max speed {launched:.3} du/s without, {kept:.5} with (overlap / dt = {overlap_speed:.3}); layers {apart_elastic:.4} and {apart:.4} apart");
    assert!(launched > 0.3 * overlap_speed, "without it the layers should fly apart");
    assert!(kept < 1e-3 * overlap_speed, "the inelastic contact left {kept} du/s");
    // The positions are pushed apart all the same.
    assert!((apart - apart_elastic).abs() < 1e-9 && apart > 0.9 * settings.thickness, "layers {apart} apart");
}

/// A fold laid on the ground and let go only loses energy (kinetic, gravitational and elastic
/// together) from step to step. The ground used to be clamped after every solve, which left the
/// solve's fixed point off the constrained one: this fold gained 108 energy units over the 3 s
/// after its release (from 122) and sprang back open, though the same fold in the air never
/// gained any. Now the gains over single steps (self-contact pushes) sum to 0.3 % of it.
#[test]
fn a_released_fold_on_the_ground_only_loses_energy() {
    let (v, t) = grid_sheet(10.0, 6.0, 30, 18);
    let settings = Settings::default();
    let lying: Vec<V3> = v.iter().map(|p| p + V3::new(0.0, 0.5 * settings.thickness, 0.0)).collect();
    let mesh = ClothMesh::new(lying, t).unwrap();
    // (The mesh may renumber its vertices: positions come from it.)
    let lying = mesh.rest.clone();
    let fabric = Fabric { density: 0.2, stretch: 1000.0, bend: 1.0, friction: 0.5 };
    let mut sim = ClothSim::new(mesh, fabric, settings, None);
    // The two corners of the edge x = +5 swing over the line x = 0.
    let grasped: Vec<usize> = (0..lying.len()).filter(|&i| lying[i].x > 4.99 && lying[i].z.abs() > 2.99).collect();
    sim.attach(&grasped.iter().map(|&i| (i, lying[i])).collect::<Vec<_>>());
    let steps = (3.0 / sim.settings.dt) as usize;
    for k in 1..=steps {
        let a = std::f64::consts::PI * (0.5 - 0.5 * (std::f64::consts::PI * k as f64 / steps as f64).cos());
        let targets: Vec<(usize, V3)> =
            grasped.iter().map(|&i| (i, V3::new(lying[i].x * a.cos(), 0.1 + lying[i].x * a.sin(), lying[i].z))).collect();
        sim.move_attachments(&targets);
        sim.step().unwrap();
    }
    sim.attach(&[]);
    let energy = |s: &ClothSim| s.kinetic_energy() + s.potential_energy() + s.elastic_energy();
    let released = energy(&sim);
    let (mut last, mut gained) = (released, 0.0);
    for _ in 0..steps {
        sim.step().unwrap();
        let now = energy(&sim);
        gained += (now - last).max(0.0);
        last = now;
    }
    println!("energy at the release {released:.3}, after 3 s {last:.3}, gained over single steps {gained:.5}");
    assert!(gained < 1e-2 * released, "the released fold gained {gained:.4} of {released:.3} over single steps");
    assert!(last < released);
    // It stays folded: the flap's corners still lie across the fold line.
    for &i in &grasped {
        assert!(sim.x[i].x < 0.0, "grasped corner {i} sprang back to x = {:.2}", sim.x[i].x);
    }
}
