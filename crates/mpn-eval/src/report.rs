//! `report.md` and its figures from an [`EvalReport`].

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::figures::{outcome_text, scene_panels, FailureGif};
use crate::plot::render_png;
use crate::records::{EpisodeRecord, EvalReport};
use crate::scenario::EvalCondition;
use crate::{EvalError, Result};

/// The paper's success rates (Stepputtis et al. 2019, 500 scenarios per feature).
const PAPER: [(EvalCondition, f64); 3] = [
    (EvalCondition::Color, 0.976),
    (EvalCondition::Size, 0.960),
    (EvalCondition::Shape, 0.790),
];

/// The files [`write_report`] wrote.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ReportFiles {
    /// `report.md`.
    pub markdown: PathBuf,
    /// `success.png`: success rate per condition with 95 % intervals.
    pub success: PathBuf,
    /// `target_error.png`: histogram of target errors per condition (when any landed).
    pub target_error: Option<PathBuf>,
    /// `uncertainty.png`: histogram of spreads, valid vs invalid (when run).
    pub uncertainty: Option<PathBuf>,
    /// `scenes.png`: rendered scenes with target and landing marked (when the report
    /// holds episode records).
    pub scenes: Option<PathBuf>,
    /// Animations of failed episodes ([`crate::figures::failure_gifs`]) the report lists,
    /// in report order (empty from [`write_report`]).
    pub failure_gifs: Vec<PathBuf>,
}

fn err(e: impl std::fmt::Display) -> String {
    e.to_string()
}

fn pct(x: f64) -> String {
    format!("{:.1} %", 100.0 * x)
}

fn cm(x: Option<f64>) -> String {
    x.map(|v| format!("{v:.2}")).unwrap_or_else(|| "–".into())
}

/// Writes `report.md`, `success.png`, `target_error.png`, `uncertainty.png` and
/// `scenes.png` into `dir` (created if missing). The scene panels re-sample the scenes of a
/// few recorded episodes (the first failure of each condition, then the first episodes),
/// so they need [`crate::EvalOptions::keep_episodes`].
pub fn write_report(report: &EvalReport, dir: &Path) -> Result<ReportFiles> {
    write_report_with(report, dir, &[])
}

/// [`write_report`], with `report.md` also listing `gifs` (animations of failed episodes
/// already written into `dir` by [`crate::figures::failure_gifs`]) and how to replay each.
pub fn write_report_with(
    report: &EvalReport,
    dir: &Path,
    gifs: &[FailureGif],
) -> Result<ReportFiles> {
    std::fs::create_dir_all(dir).map_err(|e| EvalError::io(dir, e))?;
    let files = ReportFiles {
        markdown: dir.join("report.md"),
        success: dir.join("success.png"),
        target_error: report
            .episodes
            .iter()
            .any(|e| e.target_error_cm.is_some())
            .then(|| dir.join("target_error.png")),
        uncertainty: (!report.uncertainty.valid_goal_std.is_empty()
            || !report.uncertainty.invalid_goal_std.is_empty())
        .then(|| dir.join("uncertainty.png")),
        scenes: (!report.episodes.is_empty()).then(|| dir.join("scenes.png")),
        failure_gifs: gifs.iter().map(|g| dir.join(&g.file)).collect(),
    };
    success_plot(report, &files.success)?;
    if let Some(p) = &files.target_error {
        error_histogram(report, p)?;
    }
    if let Some(p) = &files.uncertainty {
        spread_histogram(report, p)?;
    }
    let panels = if let Some(p) = &files.scenes {
        scene_panels(report, p)?
    } else {
        Vec::new()
    };
    let md = markdown(report, &files, &panels, gifs);
    mpn_data::atomic::write_atomic(&files.markdown, md.as_bytes())?;
    Ok(files)
}

/// The command line that replays episode `index` of `condition` at evaluation seed `seed`.
fn replay_command(condition: EvalCondition, index: u64, seed: u64) -> String {
    format!("cargo xtask run --condition {condition} --index {index} --seed {seed}")
}

fn markdown(
    r: &EvalReport,
    files: &ReportFiles,
    panels: &[&EpisodeRecord],
    gifs: &[FailureGif],
) -> String {
    let mut s = String::new();
    let name = |p: &Path| {
        p.file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default()
    };
    let _ = writeln!(s, "# Evaluation of `{}`\n", r.checkpoint);
    let n: usize = r.conditions.0.iter().map(|(_, c)| c.episodes).sum();
    let _ = writeln!(
        s,
        "Seed {}, {} episodes in {} conditions, evaluation protocol v{}, camera {}×{} px. \
         Wall time {:.1} s ({:.1} condition episodes/s; scenes {:.1} s, policy {:.1} s, \
         physics {:.1} s, uncertainty test {:.1} s).\n",
        r.seed,
        n,
        r.conditions.0.len(),
        r.eval_version,
        r.camera.width,
        r.camera.height,
        r.wall_s,
        r.timing.episodes_per_s,
        r.timing.scenes_s,
        r.timing.policy_s,
        r.timing.physics_s,
        r.timing.uncertainty_s,
    );
    s.push_str("| condition | episodes | successes | success rate | 95 % CI (Wilson) | target error mean / median / p95 (cm) | landed | failures | paper |\n");
    s.push_str("|---|---:|---:|---:|---|---|---:|---|---:|\n");
    for (c, cr) in &r.conditions.0 {
        let (mean, median, p95) = match &cr.target_error_cm {
            Some(t) => (Some(t.mean), Some(t.median), Some(t.p95)),
            None => (None, None, None),
        };
        let failures = if cr.failures.is_empty() {
            "–".to_string()
        } else {
            cr.failures
                .iter()
                .map(|(k, v)| format!("{k} {v}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let paper = PAPER
            .iter()
            .find(|(p, _)| p == c)
            .map(|(_, v)| pct(*v))
            .unwrap_or_else(|| "–".into());
        let _ = writeln!(
            s,
            "| {c} | {} | {} | {} | [{}, {}] | {} / {} / {} | {} | {failures} | {paper} |",
            cr.episodes,
            cr.successes,
            pct(cr.success_rate),
            pct(cr.wilson95[0]),
            pct(cr.wilson95[1]),
            cm(mean),
            cm(median),
            cm(p95),
            cr.landed,
        );
    }
    s.push_str(
        "\nTarget error: plan-view distance from the resting cube to the target bowl's centre, \
         over the episodes whose cube came to rest on the table (`landed`). The paper column is \
         Stepputtis et al. 2019 (500 scenarios per feature; its simulator, not ours).\n\n",
    );
    let u = &r.uncertainty;
    s.push_str("## Uncertainty\n\n");
    if u.scenes == 0 || u.mc_samples == 0 {
        s.push_str("Not run (0 stochastic passes or 0 scenes).\n\n");
    } else {
        let f = |x: Option<f64>| x.map(|v| format!("{v:.4}")).unwrap_or_else(|| "–".into());
        let _ = writeln!(
            s,
            "{} scenes, each with a valid command and one naming a bowl kind absent from the \
             scene; {} stochastic passes (dropout on) each. Spread = standard deviation of the \
             predicted goal over the passes, averaged over the 6 joints (rad).\n\n\
             | | mean spread (rad) |\n|---|---:|\n| valid commands | {} |\n| invalid commands | {} |\n\n\
             AUROC of the spread as a detector of invalid commands: **{}** (0.5 = chance).{}\n",
            u.scenes,
            u.mc_samples,
            f(u.valid_goal_std_mean),
            f(u.invalid_goal_std_mean),
            f(u.auroc_invalid),
            if u.non_finite > 0 {
                format!(" {} observations had non-finite goals and are left out.", u.non_finite)
            } else {
                String::new()
            }
        );
    }
    s.push_str("## Figures\n\n");
    let _ = writeln!(s, "![success rates]({})\n", name(&files.success));
    if let Some(p) = &files.target_error {
        let _ = writeln!(s, "![target error]({})\n", name(p));
    }
    if let Some(p) = &files.uncertainty {
        let _ = writeln!(s, "![goal spread]({})\n", name(p));
    }
    if let Some(p) = &files.scenes {
        let _ = writeln!(
            s,
            "![scenes]({})\n\nWhite ring between black outlines: the target bowl; cross: where \
             the cube came to rest; numbers: bowl indices. Panels:\n",
            name(p)
        );
        for e in panels {
            let _ = writeln!(
                s,
                "- {} #{} (scene seed {}): \"{}\" — {} (`{}`)",
                e.condition,
                e.index,
                e.scene_seed,
                e.sentence,
                outcome_text(e),
                replay_command(e.condition, e.index, r.seed)
            );
        }
        s.push('\n');
    }
    if !gifs.is_empty() {
        s.push_str(
            "## Failed episodes, animated\n\nEach animation replays the episode's scenario with the \
             policy, seen from the scene camera; the command line after it replays it again.\n\n",
        );
        for g in gifs {
            let _ = writeln!(
                s,
                "- [{} #{}]({}) (scene seed {}): \"{}\" — {} (`{}`)",
                g.condition,
                g.index,
                g.file,
                g.scene_seed,
                g.sentence,
                g.replayed,
                replay_command(g.condition, g.index, r.seed)
            );
        }
        s.push('\n');
    }
    s
}

fn success_plot(r: &EvalReport, path: &Path) -> Result<()> {
    let conds = &r.conditions.0;
    let n = conds.len().max(1);
    let names: Vec<&'static str> = conds.iter().map(|(c, _)| c.name()).collect();
    render_png(path, (160 + 110 * n as u32, 480), |root| {
        let mut chart = ChartBuilder::on(&root)
            .caption("Success rate (95 % Wilson interval)", ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(-0.5..(n as f64 - 0.5), 0.0..1.05)
            .map_err(err)?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n)
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 && (i as usize) < names.len() {
                    names[i as usize].to_string()
                } else {
                    String::new()
                }
            })
            .y_desc("success rate")
            .draw()
            .map_err(err)?;
        let blue = RGBColor(60, 110, 200);
        chart
            .draw_series(conds.iter().enumerate().map(|(i, (_, c))| {
                let x = i as f64;
                Rectangle::new([(x - 0.32, 0.0), (x + 0.32, c.success_rate)], blue.filled())
            }))
            .map_err(err)?;
        for (i, (c, cr)) in conds.iter().enumerate() {
            let x = i as f64;
            let [lo, hi] = cr.wilson95;
            let style = BLACK.stroke_width(2);
            chart
                .draw_series([
                    PathElement::new(vec![(x, lo), (x, hi)], style),
                    PathElement::new(vec![(x - 0.08, lo), (x + 0.08, lo)], style),
                    PathElement::new(vec![(x - 0.08, hi), (x + 0.08, hi)], style),
                ])
                .map_err(err)?;
            if let Some((_, p)) = PAPER.iter().find(|(k, _)| k == c) {
                chart
                    .draw_series([PathElement::new(
                        vec![(x - 0.32, *p), (x + 0.32, *p)],
                        RED.stroke_width(2),
                    )])
                    .map_err(err)?;
            }
            chart
                .draw_series([Text::new(
                    format!("{:.1}%", 100.0 * cr.success_rate),
                    (x, (cr.success_rate / 2.0).max(0.04)),
                    TextStyle::from(("sans-serif", 14).into_font())
                        .color(&WHITE)
                        .pos(Pos::new(HPos::Center, VPos::Center)),
                )])
                .map_err(err)?;
        }
        root.draw(&Text::new(
            "red line: paper (Stepputtis et al. 2019)",
            (70, 455),
            ("sans-serif", 13).into_font().color(&RED),
        ))
        .map_err(err)?;
        Ok(())
    })
}

/// Histogram bin counts of `xs` in `bins` bins over `[0, hi)` (the last bin takes the
/// overflow), as fractions of `xs.len()`.
fn fractions(xs: &[f64], hi: f64, bins: usize) -> Vec<f64> {
    let mut c = vec![0.0; bins];
    for &x in xs {
        let i = ((x / hi * bins as f64).floor().max(0.0) as usize).min(bins - 1);
        c[i] += 1.0;
    }
    let n = xs.len().max(1) as f64;
    c.into_iter().map(|v| v / n).collect()
}

fn step_points(f: &[f64], width: f64) -> Vec<(f64, f64)> {
    let mut pts = vec![(0.0, 0.0)];
    for (i, v) in f.iter().enumerate() {
        pts.push((i as f64 * width, *v));
        pts.push(((i + 1) as f64 * width, *v));
    }
    pts.push((f.len() as f64 * width, 0.0));
    pts
}

fn error_histogram(r: &EvalReport, path: &Path) -> Result<()> {
    let per: Vec<(EvalCondition, Vec<f64>)> = r
        .conditions
        .0
        .iter()
        .map(|(c, _)| {
            (
                *c,
                r.episodes
                    .iter()
                    .filter(|e| e.condition == *c)
                    .filter_map(|e| e.target_error_cm)
                    .collect(),
            )
        })
        .collect();
    let p95 = r
        .conditions
        .0
        .iter()
        .filter_map(|(_, c)| c.target_error_cm.as_ref().map(|t| t.p95))
        .fold(0.0f64, f64::max);
    let hi = (p95 * 1.5).clamp(5.0, 60.0).ceil();
    let bins = 30;
    let width = hi / bins as f64;
    let hists: Vec<(EvalCondition, Vec<f64>)> = per
        .iter()
        .filter(|(_, v)| !v.is_empty())
        .map(|(c, v)| (*c, fractions(v, hi, bins)))
        .collect();
    let ymax = hists
        .iter()
        .flat_map(|(_, f)| f.iter().copied())
        .fold(0.0f64, f64::max)
        .max(0.05)
        * 1.1;
    render_png(path, (800, 480), |root| {
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Target error of landed episodes (last bin: overflow)",
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..hi, 0.0..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("distance from the resting cube to the target centre (cm)")
            .y_desc("fraction of landed episodes")
            .draw()
            .map_err(err)?;
        for (i, (c, f)) in hists.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    step_points(f, width),
                    color.stroke_width(2),
                ))
                .map_err(err)?
                .label(c.name())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color));
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(err)?;
        Ok(())
    })
}

fn spread_histogram(r: &EvalReport, path: &Path) -> Result<()> {
    let u = &r.uncertainty;
    let max = u
        .valid_goal_std
        .iter()
        .chain(&u.invalid_goal_std)
        .copied()
        .fold(0.0f64, f64::max);
    let hi = if max > 0.0 { max * 1.05 } else { 1e-3 };
    let bins = 30;
    let width = hi / bins as f64;
    let fv = fractions(&u.valid_goal_std, hi, bins);
    let fi = fractions(&u.invalid_goal_std, hi, bins);
    let ymax = fv.iter().chain(&fi).copied().fold(0.05f64, f64::max) * 1.1;
    let title = format!(
        "Goal spread over {} passes (AUROC {})",
        u.mc_samples,
        u.auroc_invalid
            .map(|a| format!("{a:.3}"))
            .unwrap_or_else(|| "–".into())
    );
    render_png(path, (800, 480), |root| {
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..hi, 0.0..ymax)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("std of the goal over passes, mean of 6 joints (rad)")
            .y_desc("fraction of commands")
            .draw()
            .map_err(err)?;
        for (name, f, color) in [
            ("valid commands", &fv, RGBColor(40, 90, 200)),
            ("invalid commands", &fi, RGBColor(210, 40, 40)),
        ] {
            chart
                .draw_series(f.iter().enumerate().map(|(i, v)| {
                    let x = i as f64 * width;
                    Rectangle::new([(x, 0.0), (x + width, *v)], color.mix(0.45).filled())
                }))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 15, y + 5)], color.mix(0.45).filled())
                });
        }
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(err)?;
        Ok(())
    })
}
