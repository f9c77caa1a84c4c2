//! Garment preparation: DiffCloth's garment meshes (../shared/assets/garments) and our procedural
//! outlines become manifold cloth meshes of one piece under the vertex budget; bad input is
//! refused with a reason.

use contactforge_stages::cloth::garment::{outline_mesh, prepare, GarmentError, GarmentParams, Outline};
use contactforge_stages::cloth::{ClothMesh, ClothMeshError, V3};
use std::path::Path;

/// A minimal OBJ reader (positions and faces, polygons fanned) for the test assets.
fn read_obj(path: &Path) -> (Vec<V3>, Vec<[u32; 3]>) {
    let text = std::fs::read_to_string(path).unwrap();
    let (mut v, mut f) = (Vec::new(), Vec::new());
    for line in text.lines() {
        let mut parts = line.split_whitespace();
        match parts.next() {
            Some("v") => {
                let c: Vec<f64> = parts.take(3).map(|x| x.parse().unwrap()).collect();
                v.push(V3::new(c[0], c[1], c[2]));
            }
            Some("f") => {
                let ids: Vec<u32> = parts.map(|x| x.split('/').next().unwrap().parse::<u32>().unwrap() - 1).collect();
                for k in 1..ids.len() - 1 {
                    f.push([ids[0], ids[k], ids[k + 1]]);
                }
            }
            _ => {}
        }
    }
    (v, f)
}

fn garments_dir() -> Option<std::path::PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets/garments");
    dir.exists().then_some(dir)
}

fn boundary_length(mesh: &ClothMesh) -> f64 {
    mesh.edges.iter().filter(|e| e.is_boundary()).map(|e| (mesh.rest[e.v[1] as usize] - mesh.rest[e.v[0] as usize]).norm()).sum()
}

#[test]
fn shared_garments_prepare_under_the_budget() {
    let Some(dir) = garments_dir() else {
        eprintln!("../shared/assets/garments missing: skipped");
        return;
    };
    let params = GarmentParams::default();
    for name in ["dress", "hat", "skirt", "sock", "tshirt", "tshirt_flattened"] {
        let (v, f) = read_obj(&dir.join(format!("{name}.obj")));
        let input = prepare(&v, &f, &GarmentParams { max_vertices: usize::MAX, ..params.clone() }).unwrap();
        let mesh = prepare(&v, &f, &params).unwrap();
        // Manifold and one piece by construction of ClothMesh; check the budget and that
        // decimation kept the shape: area and outline within a few percent.
        let (a0, a1) = (input.total_rest_area(), mesh.total_rest_area());
        let (b0, b1) = (boundary_length(&input), boundary_length(&mesh));
        println!("{name}: {} -> {} vertices, area {a0:.2} -> {a1:.2}, boundary {b0:.2} -> {b1:.2}", v.len(), mesh.vertex_count());
        assert!(mesh.vertex_count() <= params.max_vertices);
        assert!((a1 - a0).abs() < 0.03 * a0, "{name}: area changed {a0} -> {a1}");
        assert!((b1 - b0).abs() < 0.05 * b0.max(1e-9), "{name}: outline changed {b0} -> {b1}");
        // Normalized and laid front up: longest horizontal extent = size, thinnest axis vertical.
        let (lo, hi) = mesh.rest.iter().fold((V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY)), |(l, h), p| (l.inf(p), h.sup(p)));
        let extent = hi - lo;
        assert!((extent.x.max(extent.z) - params.size).abs() < 1e-9);
        assert!(extent.y <= extent.x.min(extent.z) + 1e-9, "{name}: not lying flat, extent {extent:?}");
    }
    // The dress is the one over budget.
    let (v, f) = read_obj(&dir.join("dress.obj"));
    assert!(v.len() > 3500);
    let small = prepare(&v, &f, &GarmentParams { max_vertices: 1500, ..params }).unwrap();
    assert!(small.vertex_count() <= 1500 && small.vertex_count() > 1400);
}

#[test]
fn outlines_make_manifold_sheets() {
    for outline in Outline::ALL {
        let (v, f) = outline_mesh(outline, 10.0, 0.35);
        let mesh = prepare(&v, &f, &GarmentParams::default()).unwrap();
        let (lo, hi) = mesh.rest.iter().fold((V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY)), |(l, h), p| (l.inf(p), h.sup(p)));
        println!(
            "{}: {} vertices, {} triangles, extent {:?}",
            outline.name(),
            mesh.vertex_count(),
            mesh.triangles.len(),
            (hi - lo).as_slice()
        );
        assert!(mesh.vertex_count() > 300 && mesh.vertex_count() < 3500);
        assert!((hi.y - lo.y).abs() < 1e-9, "outline sheets are flat");
        // Every triangle faces up.
        for t in &mesh.triangles {
            let [a, b, c] = t.map(|i| mesh.rest[i as usize]);
            assert!((b - a).cross(&(c - a)).y > 0.0);
        }
    }
}

#[test]
fn non_manifold_input_is_refused_with_the_reason() {
    // Three triangles on one edge (a "book" of pages).
    let v = vec![V3::zeros(), V3::x(), V3::y(), V3::z(), -V3::y()];
    let f = vec![[0, 1, 2], [1, 0, 3], [0, 1, 4]];
    let err = prepare(&v, &f, &GarmentParams::default()).unwrap_err();
    assert_eq!(err, GarmentError::Mesh(ClothMeshError::NonManifoldEdge(0, 1, 3)));
    assert!(err.to_string().contains("non-manifold"));
    // Two fans touching at one vertex (a bow tie).
    let v = vec![V3::zeros(), V3::new(1.0, 0.0, 0.0), V3::new(1.0, 0.0, 1.0), V3::new(-1.0, 0.0, 0.0), V3::new(-1.0, 0.0, -1.0)];
    let f = vec![[0, 1, 2], [0, 3, 4]];
    let err = ClothMesh::new(v, f).unwrap_err();
    assert!(matches!(err, ClothMeshError::NonManifoldVertex(0, 2)), "{err}");
    // A second piece is dropped, not an error.
    let (mut v, mut f) = outline_mesh(Outline::Rectangle, 10.0, 0.5);
    let n = v.len() as u32;
    v.extend([V3::new(50.0, 0.0, 0.0), V3::new(51.0, 0.0, 0.0), V3::new(50.0, 0.0, 1.0)]);
    f.push([n, n + 2, n + 1]);
    let mesh = prepare(&v, &f, &GarmentParams::default()).unwrap();
    assert_eq!(mesh.vertex_count(), n as usize);
}
