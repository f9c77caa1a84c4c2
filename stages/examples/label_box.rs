//! Label a procedural box with the built-in forge_hand: rigid grasps whose forces lie inside
//! their friction cones and sum to the stored wrench. A box is already watertight, so the scene
//! is built straight from it (no remesh, no Python).
//!
//! `cargo run --release -p contactforge-stages --example label_box`

use contactforge_stages::hand::{geometry, spec::HandSpec, HandModel};
use contactforge_stages::rigid::{generate, grid_cell, scene::Scene, HandContext, LabelParams};
use contactforge_stages::{mass, procedural, regions, seed, surface};

fn main() -> anyhow::Result<()> {
    let spec: HandSpec = toml::from_str(include_str!("../../manifests/hands/forge_hand.toml"))?;
    let robot = urdf_rs::read_from_string(include_str!("../../manifests/hands/forge_hand.urdf"))?;
    let shapes = geometry::from_urdf(&robot, &mut |file: &str| Err(format!("forge_hand names no mesh file, not even {file}")))?;
    let hand = HandModel::build(&spec, robot, &shapes, 1)?;

    // A 6 x 4 x 9 cm box of 500 kg/m^3, its cloud (inward normals) and k-means regions.
    let mesh = procedural::box_mesh([0.06, 0.04, 0.09]);
    let cloud = surface::sample(&mesh, &Default::default(), 2);
    let regions = regions::regions(&cloud.points, &cloud.normals, 32, 3);
    let m = mass::mass_properties(&mesh);
    let params = LabelParams { examples: 4, ..Default::default() };
    let density = 500.0;
    let inertia = m.inertia_unit_density.map(|row| row.map(|x| x * density));
    let scene = Scene::new(&mesh, &cloud.points, &cloud.normals, &regions, m.volume * density, inertia, grid_cell(&hand, &params))
        .map_err(anyhow::Error::msg)?;

    let (grasps, stats) = generate(&scene, &HandContext::new(&hand, &params), &params, &mut seed::rng(4));
    println!("{} grasps from {} palm poses", grasps.len(), stats.attempts);
    for g in &grasps {
        let mut sum = [0.0; 3];
        for (f, n) in g.forces.iter().zip(&g.contact_normals) {
            let normal = f[0] * n[0] + f[1] * n[1] + f[2] * n[2];
            let tangent = (0..3).map(|a| (f[a] - normal * n[a]).powi(2)).sum::<f64>().sqrt();
            assert!(tangent <= g.friction * normal * (1.0 + 1e-9), "a force leaves its friction cone");
            (0..3).for_each(|a| sum[a] += f[a]);
        }
        assert!((0..3).all(|a| (sum[a] - g.wrench[a]).abs() < 1e-9), "forces do not sum to the wrench");
        println!("  {} contacts, mu {:.2}, net force {:.3?} N, penetration {:.2} mm", g.forces.len(), g.friction, sum, g.penetration * 1e3);
    }
    anyhow::ensure!(!grasps.is_empty(), "no grasp found");
    Ok(())
}
