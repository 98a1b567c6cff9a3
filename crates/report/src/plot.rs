//! SVG chart helpers for the figures of the report and the paper.
//!
//! Everything here is a thin layer over [`plotters`] with its SVG backend and its built-in
//! (naive) text layout, so no system fonts or C libraries are needed: the SVG viewer picks the
//! actual `sans-serif` font. The helpers never panic on awkward data (empty slices, NaN, ±inf,
//! a single point, zero-width ranges): non-finite values are skipped or shown as "no data",
//! degenerate axis ranges are widened, and inconsistent shapes are reported as errors that name
//! the output file. Each chart is rendered in memory first and written in one go, so a chart
//! that fails to draw leaves no half-written file behind.

use std::collections::HashMap;
use std::ops::Range;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;

use plotters::coord::Shift;
use plotters::drawing::DrawingAreaErrorKind;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::ReportError;

/// One named line of a chart.
///
/// `points` are `(x, y)` pairs drawn in the given order; a non-finite pair breaks the line
/// (it is skipped, and the line resumes at the next finite pair). `dashed` draws the line
/// dashed, e.g. to tell a reference or target signal from a measured one.
#[derive(Debug, Clone, PartialEq)]
pub struct Series<'a> {
    /// Legend text of the line.
    pub label: &'a str,
    /// The `(x, y)` points of the line, in drawing order.
    pub points: Vec<(f64, f64)>,
    /// Draw the line dashed instead of solid.
    pub dashed: bool,
    /// The line's colour; `None` takes the palette's colour of the series' position.
    pub colour: Option<Rgb>,
}

/// A colour, as 8-bit red, green and blue.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rgb(pub u8, pub u8, pub u8);

impl Rgb {
    /// Black: the target force and other references.
    pub const BLACK: Rgb = Rgb(0, 0, 0);
    /// Dark gray: the true stiffness and other ground truths.
    pub const GRAY: Rgb = Rgb(90, 90, 90);

    fn rgb(self) -> RGBColor {
        RGBColor(self.0, self.1, self.2)
    }
}

/// The colour of combination number `i` of a run (its position in the bench's list of
/// combinations): the same in every panel of every plot of the run. The first ten are the
/// Tableau 10 palette less its gray (kept for ground truths), further ones generated hues.
///
/// ```
/// use adaptigrip_report::plot::combination_colour;
/// assert_eq!(combination_colour(0), combination_colour(0));
/// assert_ne!(combination_colour(0), combination_colour(1));
/// ```
pub fn combination_colour(i: usize) -> Rgb {
    let RGBColor(r, g, b) = series_colour(i);
    Rgb(r, g, b)
}

/// Writes a line chart with a legend, axis labels and a title to the SVG file `path`.
///
/// The axis ranges are fitted to the finite points of all series with a small margin, and
/// non-finite points are skipped. Each series gets a distinct colour from a fixed palette of
/// ten (further series get generated hues). An empty series set, or one without any finite
/// point, still writes a valid SVG, with a note in the plot instead of data, so that a batch
/// of figures does not fail because one run produced nothing.
pub fn line_chart(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
) -> Result<(), ReportError> {
    let entries = line_legend(series);
    let legend_w = legend_width(&entries);
    let height = LINE_HEIGHT.max(legend_height(&entries) + 120);
    let x_range = padded_range(finite_bounds(series_points(series).map(|p| p.0)), 0.02);
    render_to_file(path, (LINE_PLOT_WIDTH + legend_w, height), |root| {
        let body = root.titled(title, title_style())?;
        let (plot, legend) = body.split_horizontally(LINE_PLOT_WIDTH);
        draw_line_panel(
            &plot,
            &legend,
            &LinePanel {
                x_label: Some(x_label),
                y_label,
                series,
                entries: &entries,
                x_range,
                x_label_area: 60,
                log_y: false,
            },
        )
    })
}

/// Writes several line charts stacked vertically into one SVG file `path`, e.g. force,
/// stiffness estimate and control effort of one closed-loop run over a common time axis.
///
/// Each panel is `(title, y_label, series)` and has its own y range and legend, while all
/// panels share one x range (fitted to the data of all panels) so that the time axes line up;
/// the x label is written once, under the bottom panel. Empty or all-NaN panels get a note as
/// in [`line_chart`]; an empty `panels` slice writes an SVG that only holds a note.
pub fn stacked_line_charts(
    path: &Path,
    x_label: &str,
    panels: &[(&str, &str, Vec<Series<'_>>)],
) -> Result<(), ReportError> {
    let panels: Vec<Panel<'_>> = panels
        .iter()
        .map(|(title, y_label, series)| Panel {
            title: title.to_string(),
            y_label: y_label.to_string(),
            series: series.clone(),
            log_y: false,
        })
        .collect();
    stacked_panels(path, x_label, &panels)
}

/// One panel of [`stacked_panels`].
#[derive(Debug, Clone, PartialEq)]
pub struct Panel<'a> {
    /// The panel's title.
    pub title: String,
    /// The y axis's label, with its unit.
    pub y_label: String,
    /// The lines.
    pub series: Vec<Series<'a>>,
    /// A logarithmic y axis (points with y ≤ 0 are skipped then).
    pub log_y: bool,
}

/// Whether values spanning `values` want a logarithmic axis: all finite ones positive and
/// the largest more than ten times the smallest.
///
/// ```
/// use adaptigrip_report::plot::spans_decades;
/// assert!(spans_decades([0.05, 0.4, 6.0].into_iter()));
/// assert!(!spans_decades([1.0, 4.0].into_iter()));
/// assert!(!spans_decades([0.0, 40.0].into_iter()));
/// ```
pub fn spans_decades(values: impl Iterator<Item = f64>) -> bool {
    match finite_bounds(values) {
        Some((lo, hi)) => lo > 0.0 && hi > 10.0 * lo,
        None => false,
    }
}

/// [`stacked_line_charts`] with a [`Panel`] each, whose y axis may be logarithmic.
pub fn stacked_panels(path: &Path, x_label: &str, panels: &[Panel<'_>]) -> Result<(), ReportError> {
    let panels: Vec<(&str, &str, &[Series<'_>], bool)> = panels
        .iter()
        .map(|p| {
            (
                p.title.as_str(),
                p.y_label.as_str(),
                p.series.as_slice(),
                p.log_y,
            )
        })
        .collect();
    if panels.is_empty() {
        return note_chart(path, "", "no panels to plot");
    }
    let legends: Vec<Vec<LegendEntry>> = panels.iter().map(|p| line_legend(p.2)).collect();
    let legend_w = legends.iter().map(|e| legend_width(e)).max().unwrap_or(0);
    let x_range = padded_range(
        finite_bounds(panels.iter().flat_map(|p| series_points(p.2)).map(|p| p.0)),
        0.02,
    );
    let last = panels.len() - 1;
    let heights: Vec<u32> = legends
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let base = PANEL_HEIGHT.max(legend_height(e) + 70);
            if i == last {
                base + 30
            } else {
                base
            }
        })
        .collect();
    let total_h: u32 = heights.iter().sum::<u32>() + 10;
    render_to_file(path, (LINE_PLOT_WIDTH + legend_w, total_h), |root| {
        let mut rest = root.margin(10, 0, 0, 0);
        for (i, ((title, y_label, series, log_y), entries)) in
            panels.iter().zip(&legends).enumerate()
        {
            let (panel, below) = rest.split_vertically(heights[i]);
            rest = below;
            let body = panel.titled(title, panel_title_style())?;
            let (plot, legend) = body.split_horizontally(LINE_PLOT_WIDTH);
            draw_line_panel(
                &plot,
                &legend,
                &LinePanel {
                    x_label: (i == last).then_some(x_label),
                    y_label,
                    series,
                    entries,
                    x_range: x_range.clone(),
                    x_label_area: if i == last { 60 } else { 35 },
                    log_y: *log_y,
                },
            )?;
        }
        Ok(())
    })
}

/// Writes a heat map of `z[row][col]` to the SVG file `path`, with `x = x_values[col]` on the
/// horizontal axis and `y = y_values[row]` on the vertical one.
///
/// Used for the paper's figure of the spectral norm ‖A(I, P)‖ over the gain plane with the
/// stability contour ‖A‖ = 1. Each value colours the cell around its grid point on a
/// viridis-like perceptual ramp (perceptually uniform and readable in grey scale), clipped to
/// `z_range = (z_lo, z_hi)`; a colour bar shows the scale. NaN cells are drawn grey, as "no
/// data". The contour `z = contour_level` is traced by marching squares on the grid and drawn
/// on top (white with a black outline, and marked on the colour bar); it is left out when the
/// level is never crossed.
///
/// `x_values` and `y_values` must be finite and strictly monotonic (increasing or decreasing),
/// and `z` must have `y_values.len()` rows of `x_values.len()` values each; otherwise an error
/// is returned. An empty grid writes an SVG with a note. A non-finite or empty `z_range` falls
/// back to the range of the finite data.
#[allow(clippy::too_many_arguments)]
pub fn heatmap(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    x_values: &[f64],
    y_values: &[f64],
    z: &[Vec<f64>],
    z_range: (f64, f64),
    contour_level: f64,
) -> Result<(), ReportError> {
    let fail = |message: String| ReportError::Draw {
        path: path.to_path_buf(),
        chart: "heat map",
        message,
    };
    if z.len() != y_values.len() {
        return Err(fail(format!(
            "z has {} rows but y_values has {} values",
            z.len(),
            y_values.len()
        )));
    }
    if let Some((row, r)) = z
        .iter()
        .enumerate()
        .find(|(_, r)| r.len() != x_values.len())
    {
        return Err(fail(format!(
            "z row {row} has {} values but x_values has {}",
            r.len(),
            x_values.len()
        )));
    }
    if x_values.is_empty() || y_values.is_empty() {
        return note_chart(path, title, "no data to plot");
    }
    let x_edges = cell_edges(x_values).map_err(|why| fail(format!("x_values {why}")))?;
    let y_edges = cell_edges(y_values).map_err(|why| fail(format!("y_values {why}")))?;
    let x_range = safe_range(min_max(&x_edges));
    let y_range = safe_range(min_max(&y_edges));
    let (z_lo, z_hi) = colour_scale_range(z_range, z);
    let contour = if contour_level.is_finite() {
        contour_lines(x_values, y_values, z, contour_level)
    } else {
        Vec::new()
    };

    render_to_file(
        path,
        (HEAT_PLOT_WIDTH + COLOUR_BAR_WIDTH, HEAT_HEIGHT),
        |root| {
            let body = root.titled(title, title_style())?;
            let (plot, bar) = body.split_horizontally(HEAT_PLOT_WIDTH);

            let mut chart = ChartBuilder::on(&plot)
                .margin(PLOT_MARGIN)
                .margin_right(20)
                .x_label_area_size(60)
                .y_label_area_size(Y_LABEL_AREA)
                .build_cartesian_2d(x_range.clone(), y_range.clone())?;
            let fx = tick_formatter(&x_range);
            let fy = tick_formatter(&y_range);
            chart
                .configure_mesh()
                .disable_mesh()
                .x_desc(x_label)
                .y_desc(y_label)
                .x_labels(8)
                .y_labels(8)
                .x_label_formatter(&fx)
                .y_label_formatter(&fy)
                .label_style(tick_style())
                .axis_desc_style(axis_desc_style())
                .draw()?;

            for (r, row) in z.iter().enumerate() {
                chart.draw_series(row.iter().enumerate().map(|(c, &v)| {
                    Rectangle::new(
                        [(x_edges[c], y_edges[r]), (x_edges[c + 1], y_edges[r + 1])],
                        cell_colour(v, z_lo, z_hi).filled(),
                    )
                }))?;
            }
            for (colour, width) in [(BLACK, 4), (WHITE, 2)] {
                chart.draw_series(
                    contour
                        .iter()
                        .map(|line| PathElement::new(line.clone(), colour.stroke_width(width))),
                )?;
            }

            // Colour bar, aligned with the plotting area of the map.
            let mut scale = ChartBuilder::on(&bar)
                .margin_top(PLOT_MARGIN)
                .margin_bottom(PLOT_MARGIN + 60)
                .margin_left(10)
                .margin_right(5)
                .right_y_label_area_size(70)
                .build_cartesian_2d(0.0..1.0, z_lo..z_hi)?;
            let fz = tick_formatter(&(z_lo..z_hi));
            scale
                .configure_mesh()
                .disable_mesh()
                .disable_x_axis()
                .y_labels(8)
                .y_label_formatter(&fz)
                .label_style(tick_style())
                .draw()?;
            const STEPS: usize = 128;
            let step = (z_hi - z_lo) / STEPS as f64;
            scale.draw_series((0..STEPS).map(|i| {
                let lo = z_lo + step * i as f64;
                let t = (i as f64 + 0.5) / STEPS as f64;
                Rectangle::new([(0.0, lo), (1.0, lo + step)], ramp(t).filled())
            }))?;
            scale.draw_series(std::iter::once(Rectangle::new(
                [(0.0, z_lo), (1.0, z_hi)],
                BLACK.stroke_width(1),
            )))?;
            if !contour.is_empty() && (z_lo..=z_hi).contains(&contour_level) {
                for (colour, width) in [(BLACK, 4), (WHITE, 2)] {
                    scale.draw_series(std::iter::once(PathElement::new(
                        vec![(0.0, contour_level), (1.0, contour_level)],
                        colour.stroke_width(width),
                    )))?;
                }
            }
            if !contour.is_empty() {
                // Key for the contour line under the colour bar.
                let (_, bar_h) = bar.dim_in_pixel();
                let y = bar_h as i32 - PLOT_MARGIN as i32 - 25;
                for (colour, width) in [(BLACK, 4), (WHITE, 2)] {
                    bar.draw(&PathElement::new(
                        vec![(10, y), (30, y)],
                        colour.stroke_width(width),
                    ))?;
                }
                let text = format!("z = {}", fmt_plain(contour_level));
                bar.draw(&Text::new(text, (36, y), legend_style()))?;
            }
            Ok(())
        },
    )
}

/// Writes a grouped bar chart to the SVG file `path`: one group per category along the
/// horizontal axis, one bar per series within each group, and a legend of the series.
///
/// Used for the summary of benchmark averages (e.g. mean tracking error of each controller in
/// each scenario). `values[series][category]` is the bar height; bars grow from zero, so
/// negative values point down, and non-finite values leave their slot empty. `values` must
/// have one row per series label with one value per category; otherwise an error is returned.
/// No categories or no series writes an SVG with a note. Long category names are written
/// vertically so that they do not overlap.
pub fn grouped_bars(
    path: &Path,
    title: &str,
    y_label: &str,
    categories: &[String],
    series_labels: &[String],
    values: &[Vec<f64>],
) -> Result<(), ReportError> {
    let fail = |message: String| ReportError::Draw {
        path: path.to_path_buf(),
        chart: "bar chart",
        message,
    };
    if values.len() != series_labels.len() {
        return Err(fail(format!(
            "values has {} rows but there are {} series labels",
            values.len(),
            series_labels.len()
        )));
    }
    if let Some((s, row)) = values
        .iter()
        .enumerate()
        .find(|(_, row)| row.len() != categories.len())
    {
        return Err(fail(format!(
            "values row {s} has {} values but there are {} categories",
            row.len(),
            categories.len()
        )));
    }
    if categories.is_empty() || series_labels.is_empty() {
        return note_chart(path, title, "no data to plot");
    }

    let entries: Vec<LegendEntry> = series_labels
        .iter()
        .enumerate()
        .map(|(i, label)| LegendEntry {
            label: label.clone(),
            colour: series_colour(i),
            swatch: Swatch::Box,
        })
        .collect();
    let legend_w = legend_width(&entries);
    let n_cat = categories.len();
    let plot_w = BAR_PLOT_WIDTH.max(80 * n_cat as u32 + Y_LABEL_AREA + 40);
    let slot_px = f64::from(plot_w - Y_LABEL_AREA - 40) / n_cat as f64;
    let longest = categories
        .iter()
        .map(|c| text_width(c, TICK_SIZE))
        .fold(0.0, f64::max);
    let vertical = longest > slot_px * 0.95;
    let x_label_area = if vertical {
        (longest as u32 + 20).clamp(40, 320)
    } else {
        40
    };
    let height = (BAR_HEIGHT + x_label_area).max(legend_height(&entries) + 120);
    let y_range = bar_range(values.iter().flatten().copied());

    render_to_file(path, (plot_w + legend_w, height), |root| {
        let body = root.titled(title, title_style())?;
        let (plot, legend) = body.split_horizontally(plot_w);
        let x_range = -0.5..n_cat as f64 - 0.5;
        let mut chart = ChartBuilder::on(&plot)
            .margin(PLOT_MARGIN)
            .margin_right(20)
            .x_label_area_size(x_label_area)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x_range, y_range.clone())?;
        let fy = tick_formatter(&y_range);
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_labels(8)
            .y_desc(y_label)
            .y_label_formatter(&fy)
            .label_style(tick_style())
            .axis_desc_style(axis_desc_style())
            .max_light_lines(4)
            .light_line_style(LIGHT_GRID)
            .bold_line_style(BOLD_GRID)
            .draw()?;

        let n_series = series_labels.len() as f64;
        let group = 0.8;
        let bar = group / n_series;
        for (s, row) in values.iter().enumerate() {
            let colour = series_colour(s);
            chart.draw_series(row.iter().enumerate().filter(|(_, v)| v.is_finite()).map(
                |(c, &v)| {
                    let left = c as f64 - group / 2.0 + bar * s as f64;
                    let v = v.clamp(y_range.start, y_range.end);
                    Rectangle::new(
                        [(left + bar * 0.06, 0.0), (left + bar * 0.94, v)],
                        colour.filled(),
                    )
                },
            ))?;
        }
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(-0.5, 0.0), (n_cat as f64 - 0.5, 0.0)],
            BLACK.stroke_width(1),
        )))?;

        // Category names under their groups; the root area uses absolute pixels, as
        // `backend_coord` does.
        for (c, name) in categories.iter().enumerate() {
            let (px, py) = chart.backend_coord(&(c as f64, y_range.start));
            if vertical {
                let style = tick_style()
                    .transform(FontTransform::Rotate270)
                    .pos(Pos::new(HPos::Right, VPos::Center));
                root.draw(&Text::new(name.as_str(), (px, py + 8), style))?;
            } else {
                let style = tick_style().pos(Pos::new(HPos::Center, VPos::Top));
                root.draw(&Text::new(name.as_str(), (px, py + 8), style))?;
            }
        }
        draw_legend(&legend, &entries)
    })
}

/// One panel of [`metric_bars`]: one metric of every combination, on its own axis.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricPanel {
    /// The panel's title.
    pub title: String,
    /// The y axis's label, with the metric's unit.
    pub y_label: String,
    /// One value per category (bar height).
    pub values: Vec<f64>,
    /// One 95 % half-width per category, drawn as an error bar (`None`: no bar).
    pub ci95: Vec<Option<f64>>,
    /// A horizontal reference line, with its legend text (e.g. the noise floor).
    pub reference: Option<(String, f64)>,
}

/// Writes one bar panel per metric side by side to the SVG file `path`, each with its own
/// axis and unit: a bar per category (`labels`, coloured `colours[i]`, the palette's where
/// `colours` is short), the 95 % confidence interval as a black error bar, and the
/// panel's reference line dashed gray. Every panel's `values` and `ci95` must have one
/// entry per label.
pub fn metric_bars(
    path: &Path,
    title: &str,
    labels: &[String],
    colours: &[Rgb],
    panels: &[MetricPanel],
) -> Result<(), ReportError> {
    let fail = |message: String| ReportError::Draw {
        path: path.to_path_buf(),
        chart: "metric bars",
        message,
    };
    for p in panels {
        if p.values.len() != labels.len() || p.ci95.len() != labels.len() {
            return Err(fail(format!(
                "panel \"{}\" has {} values and {} intervals for {} labels",
                p.title,
                p.values.len(),
                p.ci95.len(),
                labels.len()
            )));
        }
    }
    if labels.is_empty() || panels.is_empty() {
        return note_chart(path, title, "no data to plot");
    }
    let colour = |i: usize| {
        colours
            .get(i)
            .copied()
            .map_or_else(|| series_colour(i), Rgb::rgb)
    };
    let n_cat = labels.len();
    let panel_w = BAR_PLOT_WIDTH
        .min(70 * n_cat as u32 + Y_LABEL_AREA + 60)
        .max(360);
    let longest = labels
        .iter()
        .map(|c| text_width(c, TICK_SIZE))
        .fold(0.0, f64::max);
    let x_label_area = (longest as u32 + 20).clamp(40, 320);
    let height = BAR_HEIGHT + x_label_area;
    let width = panel_w * panels.len() as u32;
    render_to_file(path, (width, height), |root| {
        let body = root.titled(title, title_style())?;
        let columns = body.split_evenly((1, panels.len()));
        for (p, area) in panels.iter().zip(&columns) {
            let area = area.titled(&p.title, panel_title_style())?;
            let tops = p
                .values
                .iter()
                .zip(&p.ci95)
                .map(|(v, h)| v + h.unwrap_or(0.0));
            let reference = p.reference.as_ref().map(|r| r.1);
            let y_range = bar_range(tops.chain(reference).chain(std::iter::once(0.0)));
            let y_range = y_range.start..y_range.end * 1.08;
            let x_range = -0.5..n_cat as f64 - 0.5;
            let mut chart = ChartBuilder::on(&area)
                .margin(PLOT_MARGIN)
                .margin_right(20)
                .x_label_area_size(x_label_area)
                .y_label_area_size(Y_LABEL_AREA)
                .build_cartesian_2d(x_range, y_range.clone())?;
            let fy = tick_formatter(&y_range);
            chart
                .configure_mesh()
                .disable_x_mesh()
                .x_labels(0)
                .y_labels(8)
                .y_desc(p.y_label.as_str())
                .y_label_formatter(&fy)
                .label_style(tick_style())
                .axis_desc_style(axis_desc_style())
                .max_light_lines(4)
                .light_line_style(LIGHT_GRID)
                .bold_line_style(BOLD_GRID)
                .draw()?;
            for (i, &v) in p.values.iter().enumerate() {
                if !v.is_finite() {
                    continue;
                }
                let v = v.clamp(y_range.start, y_range.end);
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(i as f64 - 0.35, 0.0), (i as f64 + 0.35, v)],
                    colour(i).filled(),
                )))?;
                if let Some(h) = p.ci95[i].filter(|h| h.is_finite() && *h > 0.0) {
                    let (lo, hi) = (
                        (v - h).clamp(y_range.start, y_range.end),
                        (v + h).clamp(y_range.start, y_range.end),
                    );
                    let x = i as f64;
                    for segment in [
                        vec![(x, lo), (x, hi)],
                        vec![(x - 0.12, lo), (x + 0.12, lo)],
                        vec![(x - 0.12, hi), (x + 0.12, hi)],
                    ] {
                        chart.draw_series(std::iter::once(PathElement::new(
                            segment,
                            BLACK.stroke_width(2),
                        )))?;
                    }
                }
            }
            if let Some((label, value)) = &p.reference {
                if value.is_finite() && *value > 0.0 {
                    chart.draw_series(std::iter::once(DashedPathElement::new(
                        vec![(-0.5, *value), (n_cat as f64 - 0.5, *value)],
                        9,
                        6,
                        Rgb::GRAY.rgb().stroke_width(2),
                    )))?;
                    // The label in the headroom at the plot area's top left, clear of the
                    // bars and of the line.
                    let (px, py) = chart.backend_coord(&(-0.5, y_range.end));
                    let style = tick_style().pos(Pos::new(HPos::Left, VPos::Top));
                    root.draw(&Text::new(
                        format!("dashed: {label}"),
                        (px + 6, py + 3),
                        style,
                    ))?;
                }
            }
            for (i, name) in labels.iter().enumerate() {
                let (px, py) = chart.backend_coord(&(i as f64, y_range.start));
                let style = tick_style()
                    .transform(FontTransform::Rotate270)
                    .pos(Pos::new(HPos::Right, VPos::Center));
                root.draw(&Text::new(name.as_str(), (px, py + 8), style))?;
            }
        }
        Ok(())
    })
}

// ---------------------------------------------------------------------------------------------
// Layout constants and styles.

const FONT: &str = "sans-serif";
/// Font sizes as plotters counts them; the SVG backend writes `size / 1.24` as the font size.
const TITLE_SIZE: f64 = 26.0;
const PANEL_TITLE_SIZE: f64 = 21.0;
const AXIS_DESC_SIZE: f64 = 19.0;
const TICK_SIZE: f64 = 16.0;
const LEGEND_SIZE: f64 = 17.0;

const LINE_PLOT_WIDTH: u32 = 820;
const LINE_HEIGHT: u32 = 520;
const PANEL_HEIGHT: u32 = 250;
const HEAT_PLOT_WIDTH: u32 = 720;
const HEAT_HEIGHT: u32 = 640;
const COLOUR_BAR_WIDTH: u32 = 130;
const BAR_PLOT_WIDTH: u32 = 760;
const BAR_HEIGHT: u32 = 440;
const PLOT_MARGIN: u32 = 12;
const Y_LABEL_AREA: u32 = 90;

const LEGEND_ROW: u32 = 24;
const LEGEND_PAD: u32 = 10;
const SWATCH_W: i32 = 30;

const LIGHT_GRID: RGBColor = RGBColor(238, 238, 238);
const BOLD_GRID: RGBColor = RGBColor(210, 210, 210);
const NO_DATA: RGBColor = RGBColor(200, 200, 200);

/// Largest magnitude put on an axis: beyond it spans overflow and plotters' ticks break down.
const AXIS_LIMIT: f64 = 1e300;

/// Ten well separated colours: the Tableau 10 palette (matplotlib's default cycle) with its
/// gray replaced by a dark teal, so that gray stays for ground truths.
const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(0, 90, 90),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Anchors of the viridis colour map at t = 0, 1/8, ..., 1.
const VIRIDIS: [(u8, u8, u8); 9] = [
    (68, 1, 84),
    (72, 40, 120),
    (62, 73, 137),
    (49, 104, 142),
    (38, 130, 142),
    (31, 158, 137),
    (53, 183, 121),
    (110, 206, 88),
    (253, 231, 37),
];

fn title_style() -> TextStyle<'static> {
    (FONT, TITLE_SIZE).into_font().into()
}

fn panel_title_style() -> TextStyle<'static> {
    (FONT, PANEL_TITLE_SIZE).into_font().into()
}

fn axis_desc_style() -> TextStyle<'static> {
    (FONT, AXIS_DESC_SIZE).into_font().into()
}

fn tick_style() -> TextStyle<'static> {
    (FONT, TICK_SIZE).into_font().into()
}

fn legend_style() -> TextStyle<'static> {
    TextStyle::from((FONT, LEGEND_SIZE).into_font()).pos(Pos::new(HPos::Left, VPos::Center))
}

/// Rough rendered width in pixels of `text` at plotters font size `size`; generous, so that
/// the space reserved for legends and labels is rather too large than too small.
fn text_width(text: &str, size: f64) -> f64 {
    text.chars().count() as f64 * size * 0.5
}

/// Colour of series number `i`: the fixed palette first, then hues spread by the golden angle.
fn series_colour(i: usize) -> RGBColor {
    if let Some(&c) = PALETTE.get(i) {
        return c;
    }
    let hue = ((i - PALETTE.len()) as f64 * 0.618_033_988_75 + 0.05).fract();
    let (r, g, b) = HSLColor(hue, 0.7, 0.42).rgb();
    RGBColor(r, g, b)
}

/// The viridis-like ramp at `t` in [0, 1] (clamped), by linear interpolation of the anchors.
fn ramp(t: f64) -> RGBColor {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) };
    let pos = t * (VIRIDIS.len() - 1) as f64;
    let i = (pos.floor() as usize).min(VIRIDIS.len() - 2);
    let f = pos - i as f64;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let mix = |p: u8, q: u8| (f64::from(p) + (f64::from(q) - f64::from(p)) * f).round() as u8;
    RGBColor(mix(a.0, b.0), mix(a.1, b.1), mix(a.2, b.2))
}

/// Colour of a heat-map cell: NaN is "no data", anything else is clipped to the scale.
fn cell_colour(v: f64, lo: f64, hi: f64) -> RGBColor {
    if v.is_nan() {
        NO_DATA
    } else {
        ramp((v - lo) / (hi - lo))
    }
}

// ---------------------------------------------------------------------------------------------
// Rendering.

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// Why drawing into the in-memory SVG failed, as plotters describes it; [`render_to_file`]
/// turns it into a [`ReportError::Draw`] naming the file.
struct DrawFailure(String);

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for DrawFailure {
    fn from(error: DrawingAreaErrorKind<E>) -> Self {
        Self(error.to_string())
    }
}

/// What drawing into an area gives.
type Drawn = Result<(), DrawFailure>;

/// Renders an SVG of `size` pixels in memory with `draw`, then writes it to `path`.
///
/// A panic inside plotters (it has a few asserts on its inputs) is turned into an error as a
/// last line of defence; the inputs are sanitised beforehand so that this should not happen.
fn render_to_file(
    path: &Path,
    size: (u32, u32),
    draw: impl FnOnce(&Area<'_>) -> Drawn,
) -> Result<(), ReportError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, size).into_drawing_area();
        let drawn = catch_unwind(AssertUnwindSafe(|| -> Drawn {
            root.fill(&WHITE)?;
            draw(&root)?;
            root.present()?;
            Ok(())
        }))
        .unwrap_or_else(|_| Err(DrawFailure("the plotting library panicked".into())));
        drawn.map_err(|DrawFailure(message)| ReportError::Draw {
            path: path.to_path_buf(),
            chart: "chart",
            message,
        })?;
    }
    std::fs::write(path, svg).map_err(|error| ReportError::Write {
        path: path.to_path_buf(),
        error,
    })
}

/// Writes an SVG holding only `title` and a centred `message`, for charts without data.
fn note_chart(path: &Path, title: &str, message: &str) -> Result<(), ReportError> {
    render_to_file(path, (LINE_PLOT_WIDTH, 300), |root| {
        let body = root.titled(title, title_style())?;
        let (w, h) = body.dim_in_pixel();
        let style = axis_desc_style().pos(Pos::new(HPos::Center, VPos::Center));
        body.draw(&Text::new(message, (w as i32 / 2, h as i32 / 2), style))?;
        Ok(())
    })
}

/// Everything [`draw_line_panel`] needs besides the drawing areas.
struct LinePanel<'s, 'a> {
    x_label: Option<&'s str>,
    y_label: &'s str,
    series: &'s [Series<'a>],
    entries: &'s [LegendEntry],
    x_range: Range<f64>,
    x_label_area: u32,
    log_y: bool,
}

/// The colour series `i` of `series` is drawn in: its own, or the palette's at `i`.
fn line_colour(series: &Series<'_>, i: usize) -> RGBColor {
    series.colour.map_or_else(|| series_colour(i), Rgb::rgb)
}

/// Draws one line chart into `plot` and its legend into `legend`.
fn draw_line_panel(plot: &Area<'_>, legend: &Area<'_>, panel: &LinePanel<'_, '_>) -> Drawn {
    let x_range = panel.x_range.clone();
    let fx = tick_formatter(&x_range);
    let has_data;
    let centre;
    if panel.log_y {
        let y_bounds = finite_bounds(
            series_points(panel.series)
                .map(|p| p.1)
                .filter(|&y| y > 0.0),
        );
        has_data = y_bounds.is_some();
        let (lo, hi) = y_bounds.unwrap_or((0.1, 10.0));
        let (lo, hi) = (lo.max(1e-300) / 1.3, (hi * 1.3).min(AXIS_LIMIT));
        let (lo, hi) = if hi > lo * 1.01 {
            (lo, hi)
        } else {
            (lo / 2.0, hi * 2.0)
        };
        centre = (x_range.start / 2.0 + x_range.end / 2.0, (lo * hi).sqrt());
        let mut chart = ChartBuilder::on(plot)
            .margin(PLOT_MARGIN)
            .margin_right(20)
            .x_label_area_size(panel.x_label_area)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x_range.clone(), (lo..hi).log_scale())?;
        let fy = |v: &f64| fmt_log_tick(*v);
        let mut mesh = chart.configure_mesh();
        mesh.x_labels(10)
            .y_labels(8)
            .y_desc(panel.y_label)
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .label_style(tick_style())
            .axis_desc_style(axis_desc_style())
            .max_light_lines(4)
            .light_line_style(LIGHT_GRID)
            .bold_line_style(BOLD_GRID);
        if let Some(x_label) = panel.x_label {
            mesh.x_desc(x_label);
        }
        mesh.draw()?;
        let positive: Vec<Series<'_>> = panel
            .series
            .iter()
            .enumerate()
            .map(|(i, s)| Series {
                label: s.label,
                points: s
                    .points
                    .iter()
                    .map(|&(x, y)| if y > 0.0 { (x, y) } else { (x, f64::NAN) })
                    .collect(),
                dashed: s.dashed,
                colour: Some(Rgb::from(line_colour(s, i))),
            })
            .collect();
        draw_lines(&mut chart, &positive)?;
        if !has_data {
            draw_no_data(&mut chart, panel.series.is_empty(), centre)?;
        }
    } else {
        let y_bounds = finite_bounds(series_points(panel.series).map(|p| p.1));
        has_data = y_bounds.is_some();
        let y_range = padded_range(y_bounds, 0.05);
        centre = (
            x_range.start / 2.0 + x_range.end / 2.0,
            y_range.start / 2.0 + y_range.end / 2.0,
        );
        let mut chart = ChartBuilder::on(plot)
            .margin(PLOT_MARGIN)
            .margin_right(20)
            .x_label_area_size(panel.x_label_area)
            .y_label_area_size(Y_LABEL_AREA)
            .build_cartesian_2d(x_range.clone(), y_range.clone())?;
        let fy = tick_formatter(&y_range);
        let mut mesh = chart.configure_mesh();
        mesh.x_labels(10)
            .y_labels(8)
            .y_desc(panel.y_label)
            .x_label_formatter(&fx)
            .y_label_formatter(&fy)
            .label_style(tick_style())
            .axis_desc_style(axis_desc_style())
            .max_light_lines(4)
            .light_line_style(LIGHT_GRID)
            .bold_line_style(BOLD_GRID);
        if let Some(x_label) = panel.x_label {
            mesh.x_desc(x_label);
        }
        mesh.draw()?;
        draw_lines(&mut chart, panel.series)?;
        if !has_data {
            draw_no_data(&mut chart, panel.series.is_empty(), centre)?;
        }
    }
    draw_legend(legend, panel.entries)
}

impl From<RGBColor> for Rgb {
    fn from(RGBColor(r, g, b): RGBColor) -> Self {
        Rgb(r, g, b)
    }
}

/// A log axis's tick label: the value with up to three significant digits.
fn fmt_log_tick(v: f64) -> String {
    if !v.is_finite() || v <= 0.0 {
        return String::new();
    }
    if (1e-3..1e6).contains(&v) {
        let decimals = (2.0 - v.log10().floor()).clamp(0.0, 6.0) as usize;
        trim_decimals(format!("{v:.decimals$}"))
    } else {
        fmt_scientific(v)
    }
}

/// Draws `series` as lines (a lone finite point as a dot) on `chart`, whatever its axes.
fn draw_lines<CT>(chart: &mut ChartContext<'_, SVGBackend<'_>, CT>, series: &[Series<'_>]) -> Drawn
where
    CT: CoordTranslate<From = (f64, f64)>,
{
    // Solid lines first, dashed ones (targets, truths) on top, so a reference stays visible
    // where the measured lines cover it.
    let order = series
        .iter()
        .enumerate()
        .filter(|(_, s)| !s.dashed)
        .chain(series.iter().enumerate().filter(|(_, s)| s.dashed));
    for (i, s) in order {
        let style = line_colour(s, i).stroke_width(2);
        for run in finite_runs(&s.points) {
            match run.len() {
                1 => {
                    chart.draw_series(std::iter::once(Circle::new(run[0], 3, style.filled())))?;
                }
                _ if s.dashed => {
                    chart.draw_series(std::iter::once(DashedPathElement::new(run, 9, 6, style)))?;
                }
                _ => {
                    chart.draw_series(std::iter::once(PathElement::new(run, style)))?;
                }
            }
        }
    }
    Ok(())
}

/// The note of a panel without data, at `centre`.
fn draw_no_data<CT>(
    chart: &mut ChartContext<'_, SVGBackend<'_>, CT>,
    empty: bool,
    centre: (f64, f64),
) -> Drawn
where
    CT: CoordTranslate<From = (f64, f64)>,
{
    let message = if empty {
        "no data to plot"
    } else {
        "no finite data to plot"
    };
    let style = axis_desc_style().pos(Pos::new(HPos::Center, VPos::Center));
    chart.draw_series(std::iter::once(Text::new(message, centre, style)))?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Legends. They are drawn beside the plot rather than inside it, so they never hide data.

enum Swatch {
    Line { dashed: bool },
    Box,
}

struct LegendEntry {
    label: String,
    colour: RGBColor,
    swatch: Swatch,
}

fn line_legend(series: &[Series<'_>]) -> Vec<LegendEntry> {
    series
        .iter()
        .enumerate()
        .map(|(i, s)| LegendEntry {
            label: s.label.to_string(),
            colour: line_colour(s, i),
            swatch: Swatch::Line { dashed: s.dashed },
        })
        .collect()
}

/// Width in pixels of the legend column for `entries` (0 when there are none).
fn legend_width(entries: &[LegendEntry]) -> u32 {
    if entries.is_empty() {
        return 0;
    }
    let text = entries
        .iter()
        .map(|e| text_width(&e.label, LEGEND_SIZE))
        .fold(0.0, f64::max);
    (text.ceil() as u32).min(2000) + SWATCH_W as u32 + 4 * LEGEND_PAD
}

fn legend_height(entries: &[LegendEntry]) -> u32 {
    if entries.is_empty() {
        0
    } else {
        entries.len().min(10_000) as u32 * LEGEND_ROW + 2 * LEGEND_PAD
    }
}

/// Draws a framed legend at the top left of `area` (the column right of a plot).
fn draw_legend(area: &Area<'_>, entries: &[LegendEntry]) -> Drawn {
    if entries.is_empty() {
        return Ok(());
    }
    let (w, _) = area.dim_in_pixel();
    let top = PLOT_MARGIN as i32;
    let frame = (
        (0, top),
        (
            w as i32 - LEGEND_PAD as i32,
            top + legend_height(entries) as i32,
        ),
    );
    area.draw(&Rectangle::new([frame.0, frame.1], WHITE.filled()))?;
    area.draw(&Rectangle::new(
        [frame.0, frame.1],
        BOLD_GRID.stroke_width(1),
    ))?;
    let x0 = LEGEND_PAD as i32;
    for (i, e) in entries.iter().enumerate() {
        let y = top + (LEGEND_PAD + LEGEND_ROW * i as u32 + LEGEND_ROW / 2) as i32;
        match e.swatch {
            Swatch::Line { dashed: false } => {
                area.draw(&PathElement::new(
                    vec![(x0, y), (x0 + SWATCH_W, y)],
                    e.colour.stroke_width(2),
                ))?;
            }
            Swatch::Line { dashed: true } => {
                area.draw(&DashedPathElement::new(
                    vec![(x0, y), (x0 + SWATCH_W, y)],
                    9,
                    6,
                    e.colour.stroke_width(2),
                ))?;
            }
            Swatch::Box => {
                area.draw(&Rectangle::new(
                    [(x0 + 6, y - 7), (x0 + SWATCH_W - 6, y + 7)],
                    e.colour.filled(),
                ))?;
            }
        }
        area.draw(&Text::new(
            e.label.as_str(),
            (x0 + SWATCH_W + LEGEND_PAD as i32, y),
            legend_style(),
        ))?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Ranges and ticks.

/// The points of `series` with both coordinates finite, i.e. those that are drawn.
fn series_points<'s>(series: &'s [Series<'_>]) -> impl Iterator<Item = (f64, f64)> + 's {
    series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|(x, y)| x.is_finite() && y.is_finite())
}

/// Smallest and largest finite value, or `None` when there is none.
fn finite_bounds(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .filter(|v| v.is_finite())
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

fn min_max(values: &[f64]) -> (f64, f64) {
    finite_bounds(values.iter().copied()).unwrap_or((0.0, 1.0))
}

/// An axis range over `bounds`, widened by `frac` of its width on both sides; `[0, 1]` when
/// there is no data.
fn padded_range(bounds: Option<(f64, f64)>, frac: f64) -> Range<f64> {
    let Some((lo, hi)) = bounds else {
        return 0.0..1.0;
    };
    let (lo, hi) = (
        lo.clamp(-AXIS_LIMIT, AXIS_LIMIT),
        hi.clamp(-AXIS_LIMIT, AXIS_LIMIT),
    );
    let pad = (hi - lo) * frac;
    safe_range((lo - pad, hi + pad))
}

/// Makes `(lo, hi)` a usable axis range: finite, ordered and not too narrow for its magnitude
/// (plotters' tick search needs a width well above the floating-point resolution).
fn safe_range((lo, hi): (f64, f64)) -> Range<f64> {
    if !lo.is_finite() || !hi.is_finite() {
        return 0.0..1.0;
    }
    let (lo, hi) = (
        lo.min(hi).clamp(-AXIS_LIMIT, AXIS_LIMIT),
        hi.max(lo).clamp(-AXIS_LIMIT, AXIS_LIMIT),
    );
    let magnitude = lo.abs().max(hi.abs());
    let min_width = (magnitude * 1e-9).max(1e-200);
    if hi - lo >= min_width {
        return lo..hi;
    }
    let mid = lo / 2.0 + hi / 2.0;
    let half = if magnitude > 1e-200 {
        (magnitude * 0.05).max(min_width)
    } else {
        1.0
    };
    (mid - half)..(mid + half)
}

/// The y range of a bar chart: always includes zero, with head room away from it.
fn bar_range(values: impl Iterator<Item = f64>) -> Range<f64> {
    let Some((lo, hi)) = finite_bounds(values) else {
        return 0.0..1.0;
    };
    let (lo, hi) = (
        lo.clamp(-AXIS_LIMIT, AXIS_LIMIT).min(0.0),
        hi.clamp(-AXIS_LIMIT, AXIS_LIMIT).max(0.0),
    );
    let pad = (hi - lo) * 0.08;
    let lo = if lo < 0.0 { lo - pad } else { 0.0 };
    let hi = if hi > 0.0 { hi + pad } else { 0.0 };
    if hi - lo < 1e-200 {
        0.0..1.0
    } else {
        safe_range((lo, hi))
    }
}

/// The colour scale `(lo, hi)`: the requested range when it is finite and non-empty (in
/// either order), otherwise the range of the finite data.
fn colour_scale_range((lo, hi): (f64, f64), z: &[Vec<f64>]) -> (f64, f64) {
    let requested = if lo.is_finite() && hi.is_finite() && lo != hi {
        Some((lo.min(hi), lo.max(hi)))
    } else {
        None
    };
    let bounds = requested.or_else(|| finite_bounds(z.iter().flatten().copied()));
    let range = match bounds {
        Some(b) => safe_range(b),
        None => 0.0..1.0,
    };
    (range.start, range.end)
}

/// A tick-label formatter suited to the axis `range`: plain decimals with as many digits as
/// the range needs, or scientific notation for very large or very small magnitudes.
fn tick_formatter(range: &Range<f64>) -> impl Fn(&f64) -> String {
    let width = (range.end - range.start).abs();
    let magnitude = range.start.abs().max(range.end.abs());
    let scientific = !(1e-3..1e6).contains(&magnitude);
    let decimals = if width > 0.0 {
        ((-width.log10()).ceil() + 2.0).clamp(0.0, 10.0) as usize
    } else {
        3
    };
    move |&v: &f64| {
        if !v.is_finite() {
            String::new()
        } else if v == 0.0 || v.abs() < width * 1e-9 {
            "0".to_string()
        } else if scientific {
            fmt_scientific(v)
        } else {
            trim_decimals(format!("{v:.decimals$}"))
        }
    }
}

/// `v` with up to six significant digits, for texts outside the axes.
fn fmt_plain(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() {
        format!("{v}")
    } else if (1e-3..1e6).contains(&a) {
        trim_decimals(format!("{v:.6}"))
    } else {
        fmt_scientific(v)
    }
}

fn fmt_scientific(v: f64) -> String {
    let s = format!("{v:.3e}");
    match s.split_once('e') {
        Some((mantissa, exponent)) => format!("{}e{exponent}", trim_decimals(mantissa.into())),
        None => s,
    }
}

fn trim_decimals(s: String) -> String {
    if s.contains('.') {
        let t = s.trim_end_matches('0').trim_end_matches('.');
        if t == "-0" {
            "0".to_string()
        } else {
            t.to_string()
        }
    } else {
        s
    }
}

/// Splits `points` into runs of consecutive finite points (clamped to the axis limit).
fn finite_runs(points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut runs = Vec::new();
    let mut run = Vec::new();
    for &(x, y) in points {
        if x.is_finite() && y.is_finite() {
            run.push((
                x.clamp(-AXIS_LIMIT, AXIS_LIMIT),
                y.clamp(-AXIS_LIMIT, AXIS_LIMIT),
            ));
        } else if !run.is_empty() {
            runs.push(std::mem::take(&mut run));
        }
    }
    if !run.is_empty() {
        runs.push(run);
    }
    runs
}

// ---------------------------------------------------------------------------------------------
// Heat-map geometry.

/// Edges of the cells around the grid values `v` (midpoints, extended by half a step at the
/// ends); `v` must be finite and strictly monotonic.
fn cell_edges(v: &[f64]) -> Result<Vec<f64>, String> {
    if let Some(i) = v
        .iter()
        .position(|x| !x.is_finite() || x.abs() > AXIS_LIMIT)
    {
        return Err(format!("[{i}] = {} is not a usable finite value", v[i]));
    }
    if v.len() == 1 {
        let half = if v[0] == 0.0 { 0.5 } else { v[0].abs() * 0.05 };
        return Ok(vec![v[0] - half, v[0] + half]);
    }
    let increasing = v[1] > v[0];
    if let Some(i) = v.windows(2).position(|w| {
        if increasing {
            w[1] <= w[0]
        } else {
            w[1] >= w[0]
        }
    }) {
        return Err(format!(
            "are not strictly monotonic at index {}: {} then {}",
            i + 1,
            v[i],
            v[i + 1]
        ));
    }
    let n = v.len();
    let mut edges = Vec::with_capacity(n + 1);
    edges.push(v[0] - (v[1] / 2.0 - v[0] / 2.0));
    edges.extend(v.windows(2).map(|w| w[0] / 2.0 + w[1] / 2.0));
    edges.push(v[n - 1] + (v[n - 1] / 2.0 - v[n - 2] / 2.0));
    Ok(edges)
}

/// A grid edge that a contour crosses: `(row, col, vertical)` names the edge from node
/// `(row, col)` to `(row, col + 1)` (horizontal) or to `(row + 1, col)` (vertical).
type GridEdge = (usize, usize, bool);

/// The contour `z = level` as polylines, by marching squares over the grid nodes
/// `(x[col], y[row])`. Cells with a NaN corner are skipped; saddle cells are resolved by the
/// mean of their corners. Segments are joined into polylines through their shared grid edges,
/// so that thick lines have clean joins.
fn contour_lines(x: &[f64], y: &[f64], z: &[Vec<f64>], level: f64) -> Vec<Vec<(f64, f64)>> {
    let (ny, nx) = (y.len(), x.len());
    if nx < 2 || ny < 2 || z.len() != ny || z.iter().any(|r| r.len() != nx) {
        return Vec::new();
    }
    let above = |r: usize, c: usize| z[r][c] >= level;
    let mut segments: Vec<(GridEdge, GridEdge)> = Vec::new();
    for r in 0..ny - 1 {
        for c in 0..nx - 1 {
            let corners = [z[r][c], z[r][c + 1], z[r + 1][c + 1], z[r + 1][c]];
            if corners.iter().any(|v| v.is_nan()) {
                continue;
            }
            // Corners in cyclic order a, b, c, d and the edges after each: a-b, b-c, c-d, d-a.
            let state = [
                above(r, c),
                above(r, c + 1),
                above(r + 1, c + 1),
                above(r + 1, c),
            ];
            let edges: [GridEdge; 4] = [
                (r, c, false),
                (r, c + 1, true),
                (r + 1, c, false),
                (r, c, true),
            ];
            let crossed: Vec<usize> = (0..4).filter(|&i| state[i] != state[(i + 1) % 4]).collect();
            match crossed.len() {
                2 => segments.push((edges[crossed[0]], edges[crossed[1]])),
                4 => {
                    let mean = corners.iter().sum::<f64>() / 4.0;
                    let centre_above = if mean.is_nan() {
                        state[0]
                    } else {
                        mean >= level
                    };
                    if centre_above == state[0] {
                        // a and c connect through the centre: cut off b and d.
                        segments.push((edges[0], edges[1]));
                        segments.push((edges[2], edges[3]));
                    } else {
                        // Cut off a and c.
                        segments.push((edges[3], edges[0]));
                        segments.push((edges[1], edges[2]));
                    }
                }
                _ => {}
            }
        }
    }

    let point = |(r, c, vertical): GridEdge| {
        let (r1, c1) = if vertical { (r + 1, c) } else { (r, c + 1) };
        let (va, vb) = (z[r][c], z[r1][c1]);
        let t = (level - va) / (vb - va);
        let t = if t.is_finite() {
            t.clamp(0.0, 1.0)
        } else {
            0.5
        };
        let (xa, ya, xb, yb) = (x[c], y[r], x[c1], y[r1]);
        (xa + (xb - xa) * t, ya + (yb - ya) * t)
    };

    // Chain segments through shared edges; each edge is shared by at most two segments.
    let mut by_edge: HashMap<GridEdge, Vec<usize>> = HashMap::new();
    for (i, &(a, b)) in segments.iter().enumerate() {
        by_edge.entry(a).or_default().push(i);
        by_edge.entry(b).or_default().push(i);
    }
    let mut used = vec![false; segments.len()];
    let mut lines = Vec::new();
    for start in 0..segments.len() {
        if used[start] {
            continue;
        }
        used[start] = true;
        let (a, b) = segments[start];
        let mut chain = std::collections::VecDeque::from([a, b]);
        for forward in [true, false] {
            loop {
                let end = if forward {
                    chain[chain.len() - 1]
                } else {
                    chain[0]
                };
                let next = by_edge
                    .get(&end)
                    .and_then(|ids| ids.iter().copied().find(|&id| !used[id]));
                let Some(id) = next else { break };
                used[id] = true;
                let (p, q) = segments[id];
                let other = if p == end { q } else { p };
                if forward {
                    chain.push_back(other);
                } else {
                    chain.push_front(other);
                }
            }
        }
        lines.push(chain.into_iter().map(point).collect());
    }
    lines
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(path: &Path) -> String {
        assert!(path.exists(), "{} was not written", path.display());
        let svg = std::fs::read_to_string(path).unwrap();
        assert!(
            svg.starts_with("<svg"),
            "not an SVG: {}",
            &svg[..svg.len().min(80)]
        );
        assert!(svg.trim_end().ends_with("</svg>"));
        svg
    }

    fn wave(phase: f64) -> Vec<(f64, f64)> {
        (0..200)
            .map(|i| {
                let t = i as f64 * 0.05;
                (t, (t + phase).sin())
            })
            .collect()
    }

    #[test]
    fn line_chart_writes_labels_and_title() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("line.svg");
        let series = [
            Series {
                label: "measured force",
                points: wave(0.0),
                dashed: false,
                colour: None,
            },
            Series {
                label: "target force",
                points: wave(0.5),
                dashed: true,
                colour: None,
            },
        ];
        line_chart(&path, "Force tracking", "time [s]", "force [N]", &series).unwrap();
        let svg = read(&path);
        for text in [
            "Force tracking",
            "time [s]",
            "force [N]",
            "measured force",
            "target force",
        ] {
            assert!(svg.contains(text), "missing {text:?}");
        }
    }

    #[test]
    fn line_chart_survives_degenerate_data() {
        let dir = tempfile::tempdir().unwrap();
        let cases: Vec<Vec<Series<'_>>> = vec![
            vec![],
            vec![Series {
                label: "nan",
                points: vec![(f64::NAN, 1.0), (2.0, f64::NAN)],
                dashed: false,
                colour: None,
            }],
            vec![Series {
                label: "empty",
                points: vec![],
                dashed: true,
                colour: None,
            }],
            vec![Series {
                label: "single",
                points: vec![(1.0, 2.0)],
                dashed: false,
                colour: None,
            }],
            vec![Series {
                label: "flat",
                points: vec![(0.0, 3.0), (1.0, 3.0)],
                dashed: true,
                colour: None,
            }],
            vec![Series {
                label: "vertical",
                points: vec![(1.0, 0.0), (1.0, 1.0)],
                dashed: false,
                colour: None,
            }],
            vec![Series {
                label: "origin",
                points: vec![(0.0, 0.0), (0.0, 0.0)],
                dashed: false,
                colour: None,
            }],
            vec![Series {
                label: "inf and huge",
                points: vec![
                    (f64::NEG_INFINITY, 1.0),
                    (0.0, f64::INFINITY),
                    (-f64::MAX, f64::MAX),
                    (f64::MAX, -f64::MAX),
                    (1.0, 1e-320),
                ],
                dashed: false,
                colour: None,
            }],
            vec![Series {
                label: "tiny span",
                points: vec![(1e10, 1.0), (1e10 + 1e-6, 1.0 + 1e-15)],
                dashed: true,
                colour: None,
            }],
        ];
        for (i, series) in cases.iter().enumerate() {
            let path = dir.path().join(format!("case{i}.svg"));
            line_chart(&path, "degenerate", "x", "y", series).unwrap();
            let svg = read(&path);
            for s in series {
                assert!(svg.contains(s.label));
            }
        }
        let svg = read(&dir.path().join("case0.svg"));
        assert!(svg.contains("no data"));
        let svg = read(&dir.path().join("case1.svg"));
        assert!(svg.contains("no finite data"));
    }

    #[test]
    fn many_series_get_distinct_colours() {
        let colours: Vec<RGBColor> = (0..30).map(series_colour).collect();
        for (i, a) in colours.iter().enumerate() {
            for b in &colours[i + 1..] {
                assert_ne!(a, b);
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("many.svg");
        let labels: Vec<String> = (0..14).map(|i| format!("series {i}")).collect();
        let series: Vec<Series<'_>> = labels
            .iter()
            .enumerate()
            .map(|(i, l)| Series {
                label: l,
                points: wave(i as f64 * 0.3),
                dashed: i % 2 == 1,
                colour: None,
            })
            .collect();
        line_chart(&path, "many", "x", "y", &series).unwrap();
        let svg = read(&path);
        assert!(labels.iter().all(|l| svg.contains(l.as_str())));
    }

    #[test]
    fn stacked_charts_share_one_x_label() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("stacked.svg");
        let panels = vec![
            (
                "Grip force",
                "force [N]",
                vec![Series {
                    label: "force",
                    points: wave(0.0),
                    dashed: false,
                    colour: None,
                }],
            ),
            (
                "Stiffness estimate",
                "stiffness [N/m]",
                vec![
                    Series {
                        label: "estimate",
                        points: wave(1.0),
                        dashed: false,
                        colour: None,
                    },
                    Series {
                        label: "true stiffness",
                        points: vec![(0.0, 0.5), (10.0, 0.5)],
                        dashed: true,
                        colour: None,
                    },
                ],
            ),
            ("Empty panel", "u", vec![]),
        ];
        stacked_line_charts(&path, "time [s]", &panels).unwrap();
        let svg = read(&path);
        for text in [
            "Grip force",
            "Stiffness estimate",
            "stiffness [N/m]",
            "estimate",
            "true stiffness",
        ] {
            assert!(svg.contains(text), "missing {text:?}");
        }
        assert_eq!(svg.matches("time [s]").count(), 1);

        let empty = dir.path().join("none.svg");
        stacked_line_charts(&empty, "t", &[]).unwrap();
        assert!(read(&empty).contains("no panels"));
    }

    /// `(x_values, y_values, z)` of a heat map.
    type Grid = (Vec<f64>, Vec<f64>, Vec<Vec<f64>>);

    fn norm_grid() -> Grid {
        let x: Vec<f64> = (0..40).map(|i| i as f64 * 0.05).collect();
        let y: Vec<f64> = (0..30).map(|i| i as f64 * 0.1).collect();
        let z = y
            .iter()
            .map(|&p| x.iter().map(|&i| (i * i + 0.3 * p * p).sqrt()).collect())
            .collect();
        (x, y, z)
    }

    #[test]
    fn heatmap_writes_title_and_contour() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("heat.svg");
        let (x, y, z) = norm_grid();
        heatmap(
            &path,
            "Spectral norm",
            "integral gain I",
            "proportional gain P",
            &x,
            &y,
            &z,
            (0.0, 2.0),
            1.0,
        )
        .unwrap();
        let svg = read(&path);
        for text in [
            "Spectral norm",
            "integral gain I",
            "proportional gain P",
            "z = 1",
        ] {
            assert!(svg.contains(text), "missing {text:?}");
        }
        let lines = contour_lines(&x, &y, &z, 1.0);
        assert!(!lines.is_empty());
        for &(px, py) in lines.iter().flatten() {
            let v = (px * px + 0.3 * py * py).sqrt();
            assert!(
                (v - 1.0).abs() < 0.05,
                "contour point ({px}, {py}) has z = {v}"
            );
        }
        // One crossing of the whole grid: the segments join into a single polyline.
        assert_eq!(lines.len(), 1);
    }

    #[test]
    fn heatmap_without_crossing_or_with_odd_values() {
        let dir = tempfile::tempdir().unwrap();
        let (x, y, mut z) = norm_grid();
        let path = dir.path().join("nocross.svg");
        heatmap(
            &path,
            "never crossed",
            "x",
            "y",
            &x,
            &y,
            &z,
            (0.0, 5.0),
            100.0,
        )
        .unwrap();
        assert!(!read(&path).contains("z = 100"));

        z[3][4] = f64::NAN;
        z[5][6] = f64::INFINITY;
        z[7][8] = f64::NEG_INFINITY;
        for (i, range) in [
            (f64::NAN, 1.0),
            (1.0, 1.0),
            (2.0, 0.0),
            (f64::INFINITY, 0.0),
        ]
        .into_iter()
        .enumerate()
        {
            let path = dir.path().join(format!("odd{i}.svg"));
            heatmap(&path, "odd", "x", "y", &x, &y, &z, range, f64::NAN).unwrap();
            read(&path);
        }
        let xr: Vec<f64> = x.iter().rev().copied().collect();
        let zr: Vec<Vec<f64>> = z
            .iter()
            .map(|r| r.iter().rev().copied().collect())
            .collect();
        let path = dir.path().join("decreasing.svg");
        heatmap(
            &path,
            "decreasing x",
            "x",
            "y",
            &xr,
            &y,
            &zr,
            (0.0, 2.0),
            1.0,
        )
        .unwrap();
        read(&path);

        let path = dir.path().join("single.svg");
        heatmap(
            &path,
            "single",
            "x",
            "y",
            &[0.0],
            &[3.0],
            &[vec![1.0]],
            (0.0, 2.0),
            1.0,
        )
        .unwrap();
        read(&path);
        let path = dir.path().join("allnan.svg");
        heatmap(
            &path,
            "all nan",
            "x",
            "y",
            &[0.0, 1.0],
            &[0.0],
            &[vec![f64::NAN; 2]],
            (f64::NAN, f64::NAN),
            1.0,
        )
        .unwrap();
        read(&path);
        let path = dir.path().join("empty.svg");
        heatmap(
            &path,
            "empty grid",
            "x",
            "y",
            &[],
            &[],
            &[],
            (0.0, 1.0),
            1.0,
        )
        .unwrap();
        assert!(read(&path).contains("no data"));
    }

    #[test]
    fn heatmap_rejects_mismatched_or_bad_axes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.svg");
        let (x, y, z) = norm_grid();
        let bad_inputs: Vec<Grid> = vec![
            (x.clone(), y[1..].to_vec(), z.clone()),
            (x[1..].to_vec(), y.clone(), z.clone()),
            (x.clone(), y.clone(), {
                let mut z = z.clone();
                z[2].pop();
                z
            }),
            (vec![0.0, 1.0, 1.0], vec![0.0], vec![vec![0.0; 3]]),
            (vec![0.0, 2.0, 1.0], vec![0.0], vec![vec![0.0; 3]]),
            (vec![0.0, f64::NAN], vec![0.0], vec![vec![0.0; 2]]),
            (vec![0.0, 1.0], vec![f64::INFINITY], vec![vec![0.0; 2]]),
            (vec![], vec![0.0], vec![vec![0.0]]),
        ];
        for (x, y, z) in bad_inputs {
            let err = heatmap(&path, "bad", "x", "y", &x, &y, &z, (0.0, 1.0), 0.5).unwrap_err();
            assert!(format!("{err:#}").contains("bad.svg"), "{err:#}");
        }
        assert!(!path.exists());
    }

    #[test]
    fn grouped_bars_write_labels() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bars.svg");
        let categories: Vec<String> = ["soft object", "stiff object", "step"]
            .map(String::from)
            .to_vec();
        let labels: Vec<String> = ["fixed gain", "adaptive"].map(String::from).to_vec();
        let values = vec![vec![1.5, 2.0, f64::NAN], vec![0.5, -0.7, 1.2]];
        grouped_bars(
            &path,
            "Mean tracking error",
            "error [N]",
            &categories,
            &labels,
            &values,
        )
        .unwrap();
        let svg = read(&path);
        for text in [
            "Mean tracking error",
            "error [N]",
            "soft object",
            "stiff object",
            "fixed gain",
            "adaptive",
        ] {
            assert!(svg.contains(text), "missing {text:?}");
        }

        let long: Vec<String> = (0..12)
            .map(|i| format!("a rather long benchmark name {i}"))
            .collect();
        let values = vec![vec![0.0; 12], vec![f64::INFINITY; 12]];
        let path = dir.path().join("long.svg");
        grouped_bars(&path, "long", "y", &long, &labels, &values).unwrap();
        assert!(read(&path).contains("benchmark name 11"));

        let path = dir.path().join("empty.svg");
        grouped_bars(&path, "empty", "y", &[], &labels, &[vec![], vec![]]).unwrap();
        assert!(read(&path).contains("no data"));
        grouped_bars(&path, "empty", "y", &categories, &[], &[]).unwrap();
        read(&path);
    }

    #[test]
    fn grouped_bars_reject_mismatched_sizes() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.svg");
        let categories: Vec<String> = ["a", "b"].map(String::from).to_vec();
        let labels: Vec<String> = ["s"].map(String::from).to_vec();
        for values in [
            vec![],
            vec![vec![1.0]],
            vec![vec![1.0, 2.0], vec![1.0, 2.0]],
        ] {
            let err = grouped_bars(&path, "bad", "y", &categories, &labels, &values).unwrap_err();
            assert!(format!("{err:#}").contains("bad.svg"), "{err:#}");
        }
        assert!(!path.exists());
    }

    #[test]
    fn unwritable_path_is_an_error_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("missing-dir").join("x.svg");
        let err = line_chart(&path, "t", "x", "y", &[]).unwrap_err();
        assert!(format!("{err:#}").contains("missing-dir"));
    }

    #[test]
    fn tick_labels_are_compact() {
        let f = tick_formatter(&(0.0..1.0));
        assert_eq!(f(&0.30000000000000004), "0.3");
        assert_eq!(f(&-0.0), "0");
        let f = tick_formatter(&(0.0..2e7));
        assert_eq!(f(&1.5e7), "1.5e7");
        let f = tick_formatter(&(-1e-5..1e-5));
        assert_eq!(f(&5e-6), "5e-6");
        let f = tick_formatter(&(100.0..300.0));
        assert_eq!(f(&250.0), "250");
    }

    #[test]
    fn ramp_runs_from_dark_to_bright() {
        assert_eq!(ramp(0.0), RGBColor(68, 1, 84));
        assert_eq!(ramp(1.0), RGBColor(253, 231, 37));
        assert_eq!(ramp(-3.0), ramp(0.0));
        assert_eq!(ramp(f64::INFINITY), ramp(1.0));
        let lum = |c: RGBColor| 0.2126 * c.0 as f64 + 0.7152 * c.1 as f64 + 0.0722 * c.2 as f64;
        let mut last = -1.0;
        for i in 0..=100 {
            let l = lum(ramp(i as f64 / 100.0));
            assert!(l > last);
            last = l;
        }
    }
}
