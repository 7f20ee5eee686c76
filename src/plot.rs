//! PNG figures of time series: panels of lines against time, optionally over shaded spans
//! (the daemon's state), laid out on a grid. `aadc sim`, `aadc replay` and `aadc log plot`
//! build their panels from their own data and draw them here, so every figure of the product
//! looks the same.

use std::path::Path;
use std::sync::Once;

use image::ImageEncoder as _;
use plotters::coord::Shift;
use plotters::prelude::*;

pub use plotters::style::RGBColor;

mod envelope;
pub use envelope::Envelope;

/// The embedded font (DejaVu Sans, licence in `sim/fonts/LICENSE-DejaVu.txt`): no system font
/// lookup, so figures look the same on every machine.
static FONT: &[u8] = include_bytes!("sim/fonts/DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

fn register_font() -> anyhow::Result<()> {
    static ONCE: Once = Once::new();
    let mut ok = true;
    ONCE.call_once(|| ok = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT).is_ok());
    anyhow::ensure!(ok, "the embedded DejaVu Sans font could not be loaded");
    Ok(())
}

/// Draws with `draw` (in the embedded font) on a bitmap of `size` pixels and writes it to
/// `path` as a PNG whole ([`crate::outdir::write_whole`]): a run killed mid-figure leaves the
/// old file or none, never a torn one.
fn render_png(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&DrawingArea<BitMapBackend<'_>, Shift>) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    register_font()?;
    let mut rgb = vec![0u8; size.0 as usize * size.1 as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut rgb, size).into_drawing_area();
        draw(&root)?;
        root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    }
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&rgb, size.0, size.1, image::ColorType::Rgb8)
        .map_err(|e| anyhow::anyhow!("encoding {}: {e}", path.display()))?;
    crate::outdir::write_whole(path, &png)
}

/// One line of a panel: `(time s, value)` points, joined in order; a non-finite value breaks
/// the line there.
pub struct Line {
    pub label: String,
    pub color: RGBColor,
    pub dashed: bool,
    pub points: Vec<(f64, f64)>,
}

impl Line {
    pub fn new(label: impl Into<String>, color: RGBColor, dashed: bool) -> Self {
        Self {
            label: label.into(),
            color,
            dashed,
            points: Vec::new(),
        }
    }
}

/// A span of time shaded across a panel's full height.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Band {
    pub from_s: f64,
    pub to_s: f64,
    pub color: RGBColor,
}

/// One chart: a title, a y-axis label, its lines and shaded spans. `band_legend` names the
/// span colours in the legend.
pub struct Panel {
    pub title: String,
    pub y_label: &'static str,
    pub lines: Vec<Line>,
    pub bands: Vec<Band>,
    pub band_legend: Vec<(String, RGBColor)>,
}

impl Panel {
    pub fn new(title: impl Into<String>, y_label: &'static str, lines: Vec<Line>) -> Self {
        Self {
            title: title.into(),
            y_label,
            lines,
            bands: Vec::new(),
            band_legend: Vec::new(),
        }
    }

    /// Whether there is anything to draw.
    pub fn is_empty(&self) -> bool {
        self.lines.iter().all(|l| l.points.is_empty()) && self.bands.is_empty()
    }
}

/// How many legend entries the panel shows: none for a single line (its title names it).
fn legend_entries(panel: &Panel) -> usize {
    let lines = panel
        .lines
        .iter()
        .filter(|l| l.points.iter().any(|p| p.1.is_finite()))
        .count();
    let n = lines + panel.band_legend.len();
    if n >= 2 { n } else { 0 }
}

fn y_range(panel: &Panel) -> (f64, f64) {
    let (lo, hi) = panel
        .lines
        .iter()
        .flat_map(|l| l.points.iter().map(|p| p.1))
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    let span = hi - lo;
    let pad = if span > 1e-9 {
        0.08 * span
    } else {
        0.5 * lo.abs().max(1e-3)
    };
    // Room above the data for a legend of several lines, so it hides none of them.
    let legend_pad = 0.09 * legend_entries(panel) as f64 * (span + 2.0 * pad);
    (lo - pad, hi + pad + legend_pad)
}

/// The runs of finite points of a line: a gap (NaN) in the data is a gap in the line.
fn segments(points: &[(f64, f64)]) -> impl Iterator<Item = &[(f64, f64)]> {
    points
        .split(|p| !(p.0.is_finite() && p.1.is_finite()))
        .filter(|s| !s.is_empty())
}

/// A run of points cut where it turns back vertically, each piece sharing its end with the
/// next's start. A thick line is drawn with mitred corners, and a corner that turns nearly
/// all the way back (a min/max envelope's zigzag, a noisy signal) makes a spike far beyond
/// the data, out of the panel; a piece monotone in time and value turns at most square.
fn monotone_pieces(seg: &[(f64, f64)]) -> impl Iterator<Item = &[(f64, f64)]> {
    let mut start = 0;
    let mut rising: Option<bool> = None;
    let mut cuts = Vec::new();
    for i in 1..seg.len() {
        let up = match seg[i].1.partial_cmp(&seg[i - 1].1) {
            Some(std::cmp::Ordering::Greater) => true,
            Some(std::cmp::Ordering::Less) => false,
            _ => continue,
        };
        if rising.is_some_and(|r| r != up) {
            cuts.push(&seg[start..i]);
            start = i - 1;
        }
        rising = Some(up);
    }
    cuts.push(&seg[start..]);
    cuts.into_iter()
}

/// The legend of `chart`'s labelled series, in its upper right corner: every figure's alike.
fn draw_legend<'a, CT: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'a>, CT>,
) -> anyhow::Result<()> {
    chart
        .configure_series_labels()
        .label_font((FAMILY, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| anyhow::anyhow!("legend: {e}"))
}

/// `x_label`: what the horizontal axis is, spanning `(t_min, t_max)`.
fn draw_panel(
    area: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
    panel: &Panel,
    (t_min, t_max): (f64, f64),
    x_label: &str,
) -> anyhow::Result<()> {
    let (lo, hi) = y_range(panel);
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, (FAMILY, 20))
        .margin(8)
        .margin_right(24)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(t_min..t_max, lo..hi)
        .map_err(|e| anyhow::anyhow!("chart: {e}"))?;
    let mut mesh = chart.configure_mesh();
    mesh.x_desc(x_label)
        .y_desc(panel.y_label)
        .label_style((FAMILY, 14))
        .axis_desc_style((FAMILY, 15))
        .light_line_style(RGBColor(235, 235, 235));
    if panel.lines.is_empty() {
        // A timeline of spans: its y axis means nothing.
        mesh.y_labels(0).disable_y_mesh();
    }
    mesh.draw().map_err(|e| anyhow::anyhow!("axes: {e}"))?;
    chart
        .draw_series(panel.bands.iter().map(|b| {
            Rectangle::new(
                [(b.from_s.max(t_min), lo), (b.to_s.min(t_max), hi)],
                b.color.mix(0.18).filled(),
            )
        }))
        .map_err(|e| anyhow::anyhow!("bands: {e}"))?;
    for (label, color) in &panel.band_legend {
        let color = *color;
        chart
            .draw_series(std::iter::empty::<Rectangle<(f64, f64)>>())
            .map_err(|e| anyhow::anyhow!("legend: {e}"))?
            .label(label)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 16, y + 5)], color.filled()));
    }
    for l in &panel.lines {
        let style = l.color.stroke_width(2);
        let color = l.color;
        let mut drawn = false;
        for seg in segments(&l.points).flat_map(monotone_pieces) {
            if l.dashed {
                chart.draw_series(DashedLineSeries::new(seg.iter().copied(), 6, 4, style))
            } else {
                chart.draw_series(LineSeries::new(seg.iter().copied(), style))
            }
            .map_err(|e| anyhow::anyhow!("series: {e}"))?;
            drawn = true;
        }
        if drawn {
            let dashed = l.dashed;
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
                .map_err(|e| anyhow::anyhow!("legend: {e}"))?
                .label(&l.label)
                .legend(move |(x, y)| {
                    let end = if dashed { x + 8 } else { x + 20 };
                    PathElement::new(vec![(x, y), (end, y)], color.stroke_width(2))
                });
        }
    }
    if legend_entries(panel) > 0 {
        draw_legend(&mut chart)?;
    }
    Ok(())
}

/// Draws `panels` on a `(rows, cols)` grid into the PNG at `path`, every panel over the time
/// span `t_range` (s).
pub fn draw_figure(
    path: &Path,
    panels: &[Panel],
    grid: (usize, usize),
    t_range: (f64, f64),
) -> anyhow::Result<()> {
    let (rows, cols) = grid;
    let size = (700 * cols as u32, 330 * rows as u32);
    let t_range = if t_range.1 > t_range.0 {
        t_range
    } else {
        (t_range.0, t_range.0 + 1.0)
    };
    render_png(path, size, |root| {
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        for (area, panel) in root.split_evenly((rows, cols)).iter().zip(panels) {
            draw_panel(area, panel, t_range, "time (s)")?;
        }
        Ok(())
    })
}

/// Draws one panel whose horizontal axis is `x_label` over `x_range` (not time), e.g. a
/// distribution, into the PNG at `path`.
pub fn draw_xy_figure(
    path: &Path,
    panel: &Panel,
    x_label: &str,
    x_range: (f64, f64),
) -> anyhow::Result<()> {
    render_png(path, (900, 520), |root| {
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        draw_panel(root, panel, x_range, x_label)
    })
}

/// A log axis's tick: three significant digits at most, no trailing zeros (the tick values
/// are products of floats: `0.30000000000000004` is written `0.3`).
fn log_tick_label(x: f64) -> String {
    let digits = (2 - x.abs().log10().floor() as i32).max(0) as usize;
    let text = format!("{x:.digits$}");
    if text.contains('.') {
        text.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        text
    }
}

/// A set of points drawn as dots, one colour and legend entry.
pub struct Dots {
    pub label: String,
    pub color: RGBColor,
    pub points: Vec<(f64, f64)>,
}

/// A scatter of `dots` over a logarithmic horizontal axis `x_range` (both ends > 0) and a
/// linear vertical one `y_range`, with a dashed horizontal reference line at `reference_y`
/// labelled `reference`, into the PNG at `path`. Points outside the ranges are not drawn.
pub fn draw_scatter_log_x(
    path: &Path,
    title: &str,
    (x_label, y_label): (&str, &str),
    dots: &[Dots],
    (x_range, y_range): ((f64, f64), (f64, f64)),
    (reference, reference_y): (&str, f64),
) -> anyhow::Result<()> {
    anyhow::ensure!(
        x_range.0 > 0.0 && x_range.1 > x_range.0 && y_range.1 > y_range.0,
        "a scatter needs 0 < x_min < x_max and y_min < y_max, got {x_range:?}, {y_range:?}"
    );
    render_png(path, (900, 520), |root| {
        root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FAMILY, 20))
            .margin(8)
            .margin_right(24)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d((x_range.0..x_range.1).log_scale(), y_range.0..y_range.1)
            .map_err(|e| anyhow::anyhow!("chart: {e}"))?;
        chart
            .configure_mesh()
            .x_label_formatter(&|x| log_tick_label(*x))
            .x_desc(x_label)
            .y_desc(y_label)
            .label_style((FAMILY, 14))
            .axis_desc_style((FAMILY, 15))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(|e| anyhow::anyhow!("axes: {e}"))?;
        let inside = |&(x, y): &(f64, f64)| {
            (x_range.0..=x_range.1).contains(&x) && (y_range.0..=y_range.1).contains(&y)
        };
        let grey = RGBColor(40, 40, 40);
        chart
            .draw_series(DashedLineSeries::new(
                [(x_range.0, reference_y), (x_range.1, reference_y)],
                6,
                4,
                grey.stroke_width(2),
            ))
            .map_err(|e| anyhow::anyhow!("series: {e}"))?
            .label(reference)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 8, y)], grey.stroke_width(2)));
        for d in dots {
            let color = d.color;
            chart
                .draw_series(
                    d.points
                        .iter()
                        .filter(|p| inside(p))
                        .map(|&p| Circle::new(p, 4, color.filled())),
                )
                .map_err(|e| anyhow::anyhow!("series: {e}"))?
                .label(&d.label)
                .legend(move |(x, y)| Circle::new((x + 4, y), 4, color.filled()));
        }
        draw_legend(&mut chart)
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn log_ticks_are_written_short() {
        use super::log_tick_label as l;
        assert_eq!(l(0.30000000000000004), "0.3");
        assert_eq!(l(0.7000000000000001), "0.7");
        assert_eq!(l(1.0), "1");
        assert_eq!(l(0.05), "0.05");
        assert_eq!(l(20.000000000000004), "20");
        assert_eq!(l(150.0), "150");
    }

    use super::*;

    #[test]
    fn a_gap_splits_a_line() {
        let pts = [
            (0.0, 1.0),
            (1.0, 2.0),
            (2.0, f64::NAN),
            (3.0, 3.0),
            (f64::NAN, 0.0),
        ];
        let segs: Vec<_> = segments(&pts).collect();
        assert_eq!(segs, vec![&pts[0..2], &pts[3..4]]);
    }

    #[test]
    fn a_line_is_cut_where_it_turns_back() {
        let pts = [
            (0.0, 0.0),
            (1.0, 1.0),
            (2.0, 1.0),
            (3.0, 2.0),
            (4.0, -1.0),
            (5.0, 3.0),
        ];
        let pieces: Vec<_> = monotone_pieces(&pts).collect();
        assert_eq!(pieces, vec![&pts[0..4], &pts[3..5], &pts[4..6]]);
        assert_eq!(monotone_pieces(&pts[..1]).count(), 1);
    }

    #[test]
    fn a_zigzag_stays_inside_its_panel() {
        // An envelope's zigzag: lowest and highest a few hundredths of a pixel apart.
        let mut line = Line::new("dense", RGBColor(30, 90, 200), false);
        line.points = (0..8000)
            .map(|k| (0.001 * f64::from(k), if k % 2 == 0 { -1.0 } else { 1.0 }))
            .collect();
        let dir = std::env::temp_dir().join(format!("aadc-plot-zig-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("z.png");
        draw_figure(
            &path,
            &[Panel::new("zigzag", "v", vec![line])],
            (1, 1),
            (0.0, 8.0),
        )
        .unwrap();
        let png = image::open(&path).unwrap().to_rgb8();
        std::fs::remove_dir_all(&dir).unwrap();
        let blue = |y: u32| (0..png.width()).any(|x| png.get_pixel(x, y).0 == [30, 90, 200]);
        // The line fills the plot area, and nothing of it reaches the title above it.
        assert!(blue(png.height() / 2));
        assert!(!(0..25).any(blue), "a spike out of the panel");
    }

    #[test]
    fn draws_lines_and_bands_to_png() {
        let dir = std::env::temp_dir().join(format!("aadc-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut line = Line::new("sine", RGBColor(30, 90, 200), false);
        line.points = (0..100)
            .map(|k| (0.1 * f64::from(k), (0.1 * f64::from(k)).sin()))
            .collect();
        let mut panel = Panel::new("test", "value", vec![line]);
        panel.bands.push(Band {
            from_s: 2.0,
            to_s: 5.0,
            color: RGBColor(200, 0, 0),
        });
        panel.band_legend.push(("on".into(), RGBColor(200, 0, 0)));
        let path = dir.join("t.png");
        draw_figure(&path, &[panel], (1, 1), (0.0, 10.0)).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        // Decoded by an independent reader: the size asked for, the white background and
        // the blue line drawn; and written whole: no temporary file is left beside it.
        let decoded = image::load_from_memory(&bytes).unwrap().to_rgb8();
        assert_eq!(decoded.dimensions(), (700, 330));
        assert_eq!(decoded.get_pixel(1, 1).0, [255, 255, 255]);
        assert!(decoded.pixels().any(|p| p.0 == [30, 90, 200]));
        let names: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["t.png"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
