//! Small inline SVG charts for the HTML report: no JavaScript and no files beside the page.

const WIDTH: f64 = 420.0;
const BAR: &str = "#3b7dd8";

pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn number(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e5).contains(&a) {
        format!("{v:.2e}")
    } else if a >= 100.0 {
        format!("{v:.0}")
    } else {
        format!("{v:.3}").trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Horizontal bars, one per (label, value), longest first as given.
pub fn bars(title: &str, items: &[(String, f64)]) -> String {
    let row = 18.0;
    let label_w = 150.0;
    let height = 28.0 + row * items.len() as f64;
    let max = items.iter().map(|(_, v)| *v).fold(0.0, f64::max).max(1e-12);
    let mut s = format!(
        r#"<svg class="chart" xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{height}"><text x="4" y="16" class="title">{}</text>"#,
        escape(title)
    );
    for (i, (label, v)) in items.iter().enumerate() {
        let y = 26.0 + row * i as f64;
        let w = (WIDTH - label_w - 60.0) * v / max;
        let short: String = label.chars().take(22).collect();
        s += &format!(
            r#"<text x="{}" y="{}" text-anchor="end">{}</text><rect x="{label_w}" y="{y}" width="{w:.1}" height="{}" fill="{BAR}"><title>{}: {}</title></rect><text x="{}" y="{}">{}</text>"#,
            label_w - 4.0,
            y + 12.0,
            escape(&short),
            row - 4.0,
            escape(label),
            number(*v),
            label_w + w + 4.0,
            y + 12.0,
            number(*v)
        );
    }
    s + "</svg>"
}

/// Histogram of `values` in `bins` equal bins (of log10 of the values when `log`), with the
/// count, median and range under the title.
pub fn histogram(title: &str, unit: &str, values: &[f64], bins: usize, log: bool) -> String {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite() && (!log || *v > 0.0)).collect();
    let height = 170.0;
    let mut s = format!(
        r#"<svg class="chart" xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{height}"><text x="4" y="16" class="title">{}</text>"#,
        escape(title)
    );
    if finite.is_empty() {
        return s + r#"<text x="4" y="60">no values</text></svg>"#;
    }
    let mut sorted = finite.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    let (lo, hi) = (sorted[0], sorted[sorted.len() - 1]);
    s += &format!(
        r#"<text x="4" y="32" class="sub">n = {}, median {}{}, range {} to {}{}</text>"#,
        finite.len(),
        number(median),
        if unit.is_empty() { String::new() } else { format!(" {}", escape(unit)) },
        number(lo),
        number(hi),
        if log { " (log scale)" } else { "" }
    );
    let map = |v: f64| if log { v.log10() } else { v };
    let (a, b) = (map(lo), map(hi));
    let span = if b > a { b - a } else { 1.0 };
    let mut counts = vec![0usize; bins];
    for v in &finite {
        let k = (((map(*v) - a) / span) * bins as f64) as usize;
        counts[k.min(bins - 1)] += 1;
    }
    let top = *counts.iter().max().unwrap_or(&1) as f64;
    let (x0, y0, plot_w, plot_h) = (30.0, 145.0, WIDTH - 40.0, 100.0);
    let bw = plot_w / bins as f64;
    for (k, &c) in counts.iter().enumerate() {
        let h = plot_h * c as f64 / top;
        s += &format!(
            r#"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{h:.1}" fill="{BAR}"><title>{c}</title></rect>"#,
            x0 + bw * k as f64,
            y0 - h,
            (bw - 1.0).max(0.5)
        );
    }
    s += &format!(
        r#"<line x1="{x0}" y1="{y0}" x2="{}" y2="{y0}" stroke="grey"/><text x="2" y="{}" class="sub">{}</text>"#,
        x0 + plot_w,
        y0 - plot_h + 8.0,
        top as usize
    );
    s += &format!(
        r#"<text x="{x0}" y="{}">{}</text><text x="{}" y="{}" text-anchor="end">{} {}</text>"#,
        y0 + 16.0,
        number(lo),
        x0 + plot_w,
        y0 + 16.0,
        number(hi),
        escape(unit)
    );
    s + "</svg>"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_counts_every_value_once() {
        let values: Vec<f64> = (0..100).map(|i| i as f64).collect();
        let svg = histogram("t", "m", &values, 10, false);
        let counts: usize =
            svg.match_indices("<title>").map(|(i, _)| svg[i + 7..].split('<').next().unwrap().parse::<usize>().unwrap()).sum();
        assert_eq!(counts, 100);
        assert!(svg.contains("n = 100"));
        assert!(histogram("t", "", &[], 5, true).contains("no values"));
        assert!(bars("a & b", &[("x<y".into(), 2.0)]).contains("x&lt;y"));
    }
}
