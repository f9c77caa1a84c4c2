//! Drop a tilted sheet of cloth onto the ground with the projective-dynamics simulator: it must
//! land flat, never below the ground, and come to rest.
//!
//! `cargo run --release -p contactforge-stages --example drop_sheet`

use contactforge_stages::cloth::garment::grid_sheet;
use contactforge_stages::cloth::{ClothMesh, ClothSim, Fabric, Settings, V3};

fn main() -> anyhow::Result<()> {
    let (vertices, triangles) = grid_sheet(4.0, 4.0, 16, 16);
    let mesh = ClothMesh::new(vertices, triangles)?;
    // Tilted by 20 degrees, 2.5 units up.
    let tilt = nalgebra::Rotation3::from_axis_angle(&V3::x_axis(), 0.35);
    let start: Vec<V3> = mesh.rest.iter().map(|p| tilt * p + V3::new(0.0, 2.5, 0.0)).collect();
    let mut sim = ClothSim::new(mesh, Fabric::default(), Settings::default(), Some(start));
    let mut lowest = f64::INFINITY;
    for _ in 0..(2.5 / sim.settings.dt) as usize {
        sim.step().map_err(|e| anyhow::anyhow!("{e}"))?;
        lowest = lowest.min(sim.x.iter().map(|p| p.y).fold(f64::INFINITY, f64::min));
    }
    let highest = sim.x.iter().map(|p| p.y).fold(f64::NEG_INFINITY, f64::max);
    println!("lowest point during the fall {lowest:.5}, highest at the end {highest:.5}, kinetic energy {:.2e}", sim.kinetic_energy());
    anyhow::ensure!(lowest >= 0.0 && highest < 0.1, "the sheet went into the ground or did not land flat");
    Ok(())
}
