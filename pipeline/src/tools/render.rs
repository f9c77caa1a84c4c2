//! Spot-check pictures: a record drawn from three viewpoints side by side, in pure Rust (no
//! display, no GPU). Points are splatted with a depth buffer; the object cloud is coloured by
//! the contact heatmap (grey = 0 through yellow to red = 1), forces are arrows, the hand (or the
//! deformable body's target cloud) is drawn in light blue behind them.

use std::path::Path;

pub const PANEL: usize = 320;
const BACKGROUND: [u8; 3] = [255, 255, 255];
/// Viewing directions: front (looking along -z), side (along -x), top (along -y).
pub const VIEWS: [&str; 3] = ["front", "side", "top"];

/// What to draw, in one frame (object frame or simulation domain).
pub struct Scene {
    pub points: Vec<[f32; 3]>,
    /// Per point in [0, 1]; empty for none.
    pub heat: Vec<f32>,
    /// Extra points drawn underneath (hand samples, target cloud).
    pub context: Vec<[f32; 3]>,
    /// (start, vector) arrows, scaled to the view by `arrow_scale`.
    pub arrows: Vec<([f32; 3], [f32; 3])>,
    pub arrow_scale: f32,
}

pub struct Image {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
}

/// The 2D projection shared by every view: centre and half-size of the points' bounding box.
pub struct Camera {
    centre: [f32; 3],
    half: f32,
}

impl Camera {
    pub fn fit(points: &[[f32; 3]]) -> Camera {
        let mut lo = [f32::MAX; 3];
        let mut hi = [f32::MIN; 3];
        for p in points {
            for a in 0..3 {
                lo[a] = lo[a].min(p[a]);
                hi[a] = hi[a].max(p[a]);
            }
        }
        let centre = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
        let half = (0..3).map(|a| 0.5 * (hi[a] - lo[a])).fold(1e-6, f32::max) * 1.15;
        Camera { centre, half }
    }

    /// Pixel (column, row) in the whole image and depth (larger = nearer) of point p in view v.
    pub fn project(&self, p: [f32; 3], view: usize) -> (f32, f32, f32) {
        let d: [f32; 3] = std::array::from_fn(|a| (p[a] - self.centre[a]) / self.half);
        let (u, v, depth) = match view {
            0 => (d[0], d[1], d[2]),
            1 => (-d[2], d[1], d[0]),
            _ => (d[0], -d[2], d[1]),
        };
        let s = PANEL as f32 / 2.0;
        (view as f32 * PANEL as f32 + s + u * s, s - v * s, depth)
    }
}

/// Heat colour: grey at 0, yellow in the middle, red at 1.
pub fn heat_colour(h: f32) -> [u8; 3] {
    let h = h.clamp(0.0, 1.0);
    if h < 0.5 {
        let t = h / 0.5;
        [(170.0 + 85.0 * t) as u8, (170.0 + 50.0 * t) as u8, (170.0 * (1.0 - t)) as u8]
    } else {
        let t = (h - 0.5) / 0.5;
        [255, (220.0 * (1.0 - t)) as u8, 0]
    }
}

pub fn render(scene: &Scene) -> Image {
    let (width, height) = (PANEL * VIEWS.len(), PANEL);
    let mut img = Image { width, height, rgb: BACKGROUND.repeat(width * height) };
    let mut depth = vec![f32::MIN; width * height];
    let mut all = scene.points.clone();
    all.extend(&scene.context);
    let cam = Camera::fit(&all);
    for view in 0..VIEWS.len() {
        let lo = view * PANEL;
        let mut splat = |p: [f32; 3], colour: [u8; 3], radius: i32, img: &mut Image, bias: f32| {
            let (x, y, z) = cam.project(p, view);
            for dy in -radius..=radius {
                for dx in -radius..=radius {
                    if dx * dx + dy * dy > radius * radius {
                        continue;
                    }
                    let (px, py) = (x as i32 + dx, y as i32 + dy);
                    if px < lo as i32 || px >= (lo + PANEL) as i32 || py < 0 || py >= height as i32 {
                        continue;
                    }
                    let k = py as usize * width + px as usize;
                    if z + bias > depth[k] {
                        depth[k] = z + bias;
                        img.rgb[3 * k..3 * k + 3].copy_from_slice(&colour);
                    }
                }
            }
        };
        for &p in &scene.context {
            splat(p, [150, 190, 235], 1, &mut img, -0.05);
        }
        // Hot points last within equal depth, a little in front, so contacts stay visible.
        let mut order: Vec<usize> = (0..scene.points.len()).collect();
        order.sort_by(|&a, &b| scene.heat.get(a).unwrap_or(&0.0).total_cmp(scene.heat.get(b).unwrap_or(&0.0)));
        for i in order {
            let h = scene.heat.get(i).copied().unwrap_or(0.0);
            splat(scene.points[i], heat_colour(h), 2, &mut img, 0.1 * h);
        }
        for &(start, vector) in &scene.arrows {
            let end: [f32; 3] = std::array::from_fn(|a| start[a] + vector[a] * scene.arrow_scale);
            let (x0, y0, _) = cam.project(start, view);
            let (x1, y1, _) = cam.project(end, view);
            let steps = ((x1 - x0).abs().max((y1 - y0).abs()) as usize).max(1);
            for s in 0..=steps {
                let t = s as f32 / steps as f32;
                let (x, y) = (x0 + (x1 - x0) * t, y0 + (y1 - y0) * t);
                let (px, py) = (x as i32, y as i32);
                for (ox, oy) in [(0, 0), (1, 0), (0, 1)] {
                    let (qx, qy) = (px + ox, py + oy);
                    if qx >= lo as i32 && qx < (lo + PANEL) as i32 && qy >= 0 && qy < height as i32 {
                        let k = qy as usize * width + qx as usize;
                        img.rgb[3 * k..3 * k + 3].copy_from_slice(&[20, 40, 200]);
                    }
                }
            }
        }
        // Panel separator.
        for y in 0..height {
            let k = y * width + lo;
            img.rgb[3 * k..3 * k + 3].copy_from_slice(&[200, 200, 200]);
        }
    }
    img
}

/// The image as PNG bytes.
pub fn encode_png(img: &Image, out: &mut Vec<u8>) -> anyhow::Result<()> {
    let mut enc = png::Encoder::new(out, img.width as u32, img.height as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(&img.rgb)?;
    Ok(())
}

pub fn write_png(img: &Image, path: &Path) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    encode_png(img, &mut bytes)?;
    crate::rundir::atomic::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hot_points_land_red_where_they_project() {
        // A sphere of points; a cap around +x is hot.
        let mut points = Vec::new();
        let mut heat = Vec::new();
        for i in 0..2000 {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / 2000.0;
            let r = (1.0 - z * z).sqrt();
            let phi = i as f32 * 2.399_963;
            let p = [r * phi.cos(), r * phi.sin(), z];
            heat.push(if p[0] > 0.9 { 1.0 } else { 0.0 });
            points.push(p);
        }
        let scene = Scene { points: points.clone(), heat: heat.clone(), context: vec![], arrows: vec![], arrow_scale: 1.0 };
        let img = render(&scene);
        assert!(img.rgb.chunks(3).any(|c| c != BACKGROUND), "empty image");
        let cam = Camera::fit(&points);
        // In the front and top views the +x cap faces sideways and is not hidden: its points'
        // pixels are red.
        for view in [0, 2] {
            let mut red = 0;
            let mut total = 0;
            for (p, h) in points.iter().zip(&heat) {
                if *h < 1.0 {
                    continue;
                }
                let (x, y, _) = cam.project(*p, view);
                let k = (y as usize) * img.width + x as usize;
                total += 1;
                red += usize::from(img.rgb[3 * k] > 200 && img.rgb[3 * k + 1] < 80 && img.rgb[3 * k + 2] < 80);
            }
            assert!(total > 0 && red * 10 >= total * 9, "view {view}: {red} of {total} hot points are red");
        }
    }
}
