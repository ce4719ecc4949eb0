//! The 7 channels of a trajectory over time: six joints above, the gripper below.

use std::path::Path;

use mpn_data::schema::DOF_NAMES;
use mpn_sim::RELEASE_THRESHOLD;
use plotters::prelude::*;

use crate::plot::render_png;
use crate::Result;

/// Line colours of the six joints in trajectory plots.
const JOINT_RGB: [(u8, u8, u8); 6] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (23, 190, 207),
];

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

/// Writes a plot of the 7 channels of `trajectory` over time: the six joints (radians,
/// with the goal as dotted lines when given) above, the gripper (1 closed … 0 open, with
/// the release threshold) below. The name must end in `.png`.
pub fn trajectory_figure(
    path: &Path,
    trajectory: &[[f32; 7]],
    dt: f64,
    goal: Option<[f32; 7]>,
    title: &str,
) -> Result<()> {
    crate::plot::check_extension(path, "png")?;
    super::check_trajectory(trajectory, dt, "plot")?;
    let t_end = ((trajectory.len() - 1) as f64 * dt).max(dt);
    let finite = |v: f32| v.is_finite().then_some(v as f64);
    let joint_values = trajectory
        .iter()
        .flat_map(|r| r[..6].iter().copied())
        .chain(goal.iter().flat_map(|g| g[..6].iter().copied()))
        .filter_map(finite);
    let (lo, hi) = joint_values.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
        (a.min(v), b.max(v))
    });
    let (lo, hi) = if lo.is_finite() {
        (lo - 0.1, hi + 0.1)
    } else {
        (-1.0, 1.0)
    };
    render_png(path, (900, 620), |root| {
        let (top, bottom) = root.split_vertically(440);
        let mut chart = ChartBuilder::on(&top)
            .caption(title, ("sans-serif", 20))
            .margin(10)
            .x_label_area_size(30)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .y_desc("joint angle (rad)")
            .draw()
            .map_err(err)?;
        for j in 0..6 {
            let (r, g, b) = JOINT_RGB[j];
            let color = RGBColor(r, g, b);
            chart
                .draw_series(LineSeries::new(
                    trajectory
                        .iter()
                        .enumerate()
                        .filter_map(|(k, r)| finite(r[j]).map(|v| (k as f64 * dt, v))),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(DOF_NAMES[j])
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
            if let Some(g) = goal.and_then(|g| finite(g[j])) {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(0.0, g), (t_end, g)],
                        4,
                        4,
                        color.stroke_width(1),
                    ))
                    .map_err(err)?;
            }
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(err)?;
        let mut chart = ChartBuilder::on(&bottom)
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..t_end, -0.05..1.05)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("time (s)")
            .y_desc("gripper")
            .draw()
            .map_err(err)?;
        chart
            .draw_series(DashedLineSeries::new(
                [
                    (0.0, RELEASE_THRESHOLD as f64),
                    (t_end, RELEASE_THRESHOLD as f64),
                ],
                5,
                5,
                RED.stroke_width(1),
            ))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                trajectory
                    .iter()
                    .enumerate()
                    .filter_map(|(k, r)| finite(r[6]).map(|v| (k as f64 * dt, v))),
                BLACK.stroke_width(2),
            ))
            .map_err(err)?;
        Ok(())
    })
}
