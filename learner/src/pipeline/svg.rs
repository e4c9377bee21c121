//! A minimal line-chart writer: axes with "nice" ticks, one polyline per series, a legend.
//! Plain SVG text, no plotting dependency.

use std::fmt::Write;

/// One named curve.
#[derive(Clone, Debug, PartialEq)]
pub struct Series {
    pub name: String,
    pub points: Vec<(f64, f64)>,
}

/// A chart of one or more series over a shared x axis.
#[derive(Clone, Debug, PartialEq)]
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub series: Vec<Series>,
    /// Plot log10(y) (non-positive values are dropped).
    pub log_y: bool,
}

const W: f64 = 720.0;
const H: f64 = 420.0;
const LEFT: f64 = 80.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 56.0;
const COLORS: [&str; 8] =
    ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2", "#17becf"];

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// A tick step of 1, 2 or 5 × 10^k giving about `n` ticks over `span`.
fn nice_step(span: f64, n: f64) -> f64 {
    let raw = span / n;
    let mag = 10f64.powf(raw.log10().floor());
    let f = raw / mag;
    let nice = if f < 1.5 {
        1.0
    } else if f < 3.5 {
        2.0
    } else if f < 7.5 {
        5.0
    } else {
        10.0
    };
    nice * mag
}

fn label(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-3..1e5).contains(&a) {
        format!("{v:.1e}")
    } else if a >= 100.0 || v.fract() == 0.0 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Range padded so a constant series still has height.
fn range(vals: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return None;
    }
    if hi - lo < 1e-12 * (1.0 + lo.abs()) {
        let pad = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
        return Some((lo - pad, hi + pad));
    }
    Some((lo, hi))
}

impl Chart {
    pub fn new(title: &str, x_label: &str, y_label: &str) -> Self {
        Self {
            title: title.into(),
            x_label: x_label.into(),
            y_label: y_label.into(),
            series: Vec::new(),
            log_y: false,
        }
    }

    pub fn has_data(&self) -> bool {
        self.series.iter().any(|s| s.points.iter().any(|p| p.0.is_finite() && p.1.is_finite()))
    }

    fn transformed(&self) -> Vec<(String, Vec<(f64, f64)>)> {
        self.series
            .iter()
            .map(|s| {
                let pts = s
                    .points
                    .iter()
                    .filter(|(x, y)| x.is_finite() && y.is_finite() && (!self.log_y || *y > 0.0))
                    .map(|&(x, y)| (x, if self.log_y { y.log10() } else { y }))
                    .collect();
                (s.name.clone(), pts)
            })
            .collect()
    }

    /// The chart as a standalone SVG document.
    pub fn to_svg(&self) -> String {
        let series = self.transformed();
        let mut out = String::new();
        let _ = write!(
            out,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="sans-serif" font-size="12">"#
        );
        out.push_str(r#"<rect width="100%" height="100%" fill="white"/>"#);
        let _ = write!(
            out,
            r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>"#,
            W / 2.0,
            escape(&self.title)
        );
        let xs = range(series.iter().flat_map(|s| s.1.iter().map(|p| p.0)));
        let ys = range(series.iter().flat_map(|s| s.1.iter().map(|p| p.1)));
        let (Some((x0, x1)), Some((y0, y1))) = (xs, ys) else {
            let _ = write!(
                out,
                r#"<text x="{}" y="{}" text-anchor="middle">no data</text></svg>"#,
                W / 2.0,
                H / 2.0
            );
            return out;
        };
        let (pw, ph) = (W - LEFT - RIGHT, H - TOP - BOTTOM);
        let sx = |x: f64| LEFT + (x - x0) / (x1 - x0).max(1e-300) * pw;
        let sy = |y: f64| TOP + ph - (y - y0) / (y1 - y0).max(1e-300) * ph;
        let _ = write!(
            out,
            r##"<rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##
        );
        // Ticks and grid.
        let ticks = |lo: f64, hi: f64| {
            let step = nice_step(hi - lo, 5.0);
            let mut v = (lo / step).ceil() * step;
            let mut t = Vec::new();
            while v <= hi + 1e-9 * step && t.len() < 20 {
                t.push(v);
                v += step;
            }
            t
        };
        for t in ticks(x0, x1) {
            let x = sx(t);
            let _ = write!(
                out,
                r##"<line x1="{x:.1}" y1="{TOP}" x2="{x:.1}" y2="{:.1}" stroke="#ddd"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
                TOP + ph,
                TOP + ph + 16.0,
                label(t)
            );
        }
        for t in ticks(y0, y1) {
            let y = sy(t);
            let text = if self.log_y { label(10f64.powf(t)) } else { label(t) };
            let _ = write!(
                out,
                r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
                LEFT + pw,
                LEFT - 6.0,
                y + 4.0,
                text
            );
        }
        let _ = write!(
            out,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            LEFT + pw / 2.0,
            H - 14.0,
            escape(&self.x_label)
        );
        let ylab = if self.log_y { format!("{} (log)", self.y_label) } else { self.y_label.clone() };
        let _ = write!(
            out,
            r#"<text x="18" y="{:.1}" text-anchor="middle" transform="rotate(-90 18 {:.1})">{}</text>"#,
            TOP + ph / 2.0,
            TOP + ph / 2.0,
            escape(&ylab)
        );
        // Curves (a lone point gets a dot) and the legend.
        for (i, (name, pts)) in series.iter().enumerate() {
            let color = COLORS[i % COLORS.len()];
            if pts.len() == 1 {
                let _ = write!(
                    out,
                    r#"<circle cx="{:.1}" cy="{:.1}" r="3" fill="{color}"/>"#,
                    sx(pts[0].0),
                    sy(pts[0].1)
                );
            } else if !pts.is_empty() {
                let mut d = String::with_capacity(pts.len() * 14);
                for (x, y) in pts {
                    let _ = write!(d, "{:.1},{:.1} ", sx(*x), sy(*y));
                }
                let _ = write!(
                    out,
                    r#"<polyline fill="none" stroke="{color}" stroke-width="1.5" points="{}"/>"#,
                    d.trim_end()
                );
            }
            let ly = TOP + 14.0 + 16.0 * i as f64;
            let lx = LEFT + pw - 170.0;
            let _ = write!(
                out,
                r#"<line x1="{lx:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="{color}" stroke-width="2"/><text x="{:.1}" y="{ly:.1}">{}</text>"#,
                ly - 4.0,
                lx + 18.0,
                ly - 4.0,
                lx + 24.0,
                escape(name)
            );
        }
        out.push_str("</svg>\n");
        out
    }
}

/// Charts next to each other in one SVG document, each with its own axes: for quantities with
/// different units over the same x (a sweep's return and success rate).
pub fn side_by_side(charts: &[Chart]) -> String {
    let width = W * charts.len().max(1) as f64;
    let mut out = format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{H}" viewBox="0 0 {width} {H}">"#
    );
    for (i, c) in charts.iter().enumerate() {
        // A nested <svg> is its own viewport; `x` places it.
        out += &c.to_svg().replacen("<svg ", &format!(r#"<svg x="{}" "#, W * i as f64), 1);
    }
    out.push_str("</svg>\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_polyline_per_series_with_escaped_text() {
        let mut c = Chart::new("return <ours> & dagger", "env steps", "return");
        c.series.push(Series {
            name: "train".into(),
            points: vec![(0.0, 1.0), (10.0, 3.0), (20.0, f64::NAN), (30.0, 2.0)],
        });
        c.series.push(Series { name: "eval".into(), points: vec![(5.0, 2.5)] });
        let svg = c.to_svg();
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<polyline").count(), 1);
        assert_eq!(svg.matches("<circle").count(), 1);
        assert!(svg.contains("return &lt;ours&gt; &amp; dagger"));
        // the NaN point is dropped: three points in the polyline
        let pts = svg.split("points=\"").nth(1).unwrap().split('"').next().unwrap();
        assert_eq!(pts.split(' ').count(), 3);
        let empty = Chart::new("t", "x", "y");
        assert!(!empty.has_data() && empty.to_svg().contains("no data"));
        let mut log = Chart::new("lr", "x", "lr");
        log.log_y = true;
        log.series.push(Series { name: "a".into(), points: vec![(0.0, 1e-5), (1.0, 1e-3), (2.0, 0.0)] });
        assert!(log.to_svg().contains("(log)"));
    }

    #[test]
    fn side_by_side_places_each_chart_in_its_own_viewport() {
        let mut a = Chart::new("a", "x", "y");
        a.series.push(Series { name: "s".into(), points: vec![(0.0, 1.0), (1.0, 2.0)] });
        let svg = side_by_side(&[a.clone(), a]);
        assert!(svg.starts_with(&format!(r#"<svg xmlns="http://www.w3.org/2000/svg" width="{}""#, 2.0 * W)));
        assert_eq!(svg.matches("<svg ").count(), 3);
        assert!(svg.contains(&format!(r#"<svg x="{W}" "#)));
        assert_eq!(svg.matches("</svg>").count(), 3);
    }

    #[test]
    fn nice_ticks() {
        assert_eq!(nice_step(10.0, 5.0), 2.0);
        assert_eq!(nice_step(1000.0, 5.0), 200.0);
        assert!((nice_step(0.3, 5.0) - 0.05).abs() < 1e-12);
        assert_eq!(label(2.0), "2");
        assert_eq!(label(0.25), "0.25");
        assert_eq!(label(1.5e6), "1.5e6");
    }
}
