//! Merging the parts of a sharded evaluation ([`crate::EvalOptions::shard`]) into the
//! report of the whole one: the records of every part, the condition summaries and the
//! uncertainty figures recomputed from them, timings summed.

use crate::records::{summarize_condition, ConditionMap, EvalReport, Timing, UncertaintyReport};
use crate::{EvalError, Result};

fn bad(message: String) -> EvalError {
    EvalError::InvalidArgument {
        what: "merge",
        message,
    }
}

/// The report of the whole evaluation from all `N` parts of a sharded one (in any order).
/// Errors name what does not fit: parts of different evaluations (checkpoint, seed,
/// protocol version, camera, conditions, MC passes), a part missing or given twice, or a
/// whole (unsharded) report.
pub fn merge_reports(parts: &[EvalReport]) -> Result<EvalReport> {
    let Some(first) = parts.first() else {
        return Err(bad("no reports to merge".into()));
    };
    let Some([_, n]) = first.shard else {
        return Err(bad(
            "the first report is not part of a sharded evaluation".into()
        ));
    };
    let mut seen = vec![false; n];
    for (k, p) in parts.iter().enumerate() {
        let [i, m] = p
            .shard
            .ok_or_else(|| bad(format!("report {k} is not part of a sharded evaluation")))?;
        if m != n || i >= n {
            return Err(bad(format!(
                "report {k} is part {i}/{m}, the first is of {n}"
            )));
        }
        if std::mem::replace(&mut seen[i], true) {
            return Err(bad(format!("part {i}/{n} is given twice")));
        }
        let same = p.checkpoint == first.checkpoint
            && p.seed == first.seed
            && p.eval_version == first.eval_version
            && p.camera == first.camera
            && p.uncertainty.mc_samples == first.uncertainty.mc_samples
            && p.uncertainty.scenes == first.uncertainty.scenes
            && p.conditions
                .0
                .iter()
                .map(|c| c.0)
                .eq(first.conditions.0.iter().map(|c| c.0));
        if !same {
            return Err(bad(format!(
                "part {i}/{n} belongs to another evaluation (checkpoint, seed, version, camera, conditions or MC passes differ)"
            )));
        }
    }
    if let Some(i) = seen.iter().position(|s| !s) {
        return Err(bad(format!("part {i}/{n} is missing")));
    }
    let order: Vec<_> = first.conditions.0.iter().map(|c| c.0).collect();
    let mut episodes: Vec<_> = parts.iter().flat_map(|p| p.episodes.clone()).collect();
    episodes.sort_by_key(|e| (order.iter().position(|c| *c == e.condition), e.index));
    let conditions = order
        .iter()
        .map(|&c| {
            let records: Vec<_> = episodes
                .iter()
                .filter(|e| e.condition == c)
                .cloned()
                .collect();
            (c, summarize_condition(&records))
        })
        .collect();
    let mut scenes: Vec<_> = parts
        .iter()
        .flat_map(|p| p.uncertainty.per_scene.clone())
        .collect();
    scenes.sort_by_key(|s| s.index);
    let valid: Vec<f64> = scenes.iter().filter_map(|s| s.valid).collect();
    let invalid: Vec<f64> = scenes.iter().filter_map(|s| s.invalid).collect();
    let non_finite = parts.iter().map(|p| p.uncertainty.non_finite).sum();
    let sum = |f: fn(&Timing) -> f64| parts.iter().map(|p| f(&p.timing)).sum::<f64>();
    let condition_episodes = episodes.len() as f64;
    let condition_s = sum(|t| t.scenes_s + t.policy_s + t.physics_s);
    Ok(EvalReport {
        checkpoint: first.checkpoint.clone(),
        seed: first.seed,
        conditions: ConditionMap(conditions),
        uncertainty: UncertaintyReport::from_spreads(
            first.uncertainty.mc_samples,
            first.uncertainty.scenes,
            valid,
            invalid,
            non_finite,
            Vec::new(),
        ),
        wall_s: parts.iter().map(|p| p.wall_s).sum(),
        eval_version: first.eval_version,
        camera: first.camera.clone(),
        timing: Timing {
            scenes_s: sum(|t| t.scenes_s),
            policy_s: sum(|t| t.policy_s),
            physics_s: sum(|t| t.physics_s),
            uncertainty_s: sum(|t| t.uncertainty_s),
            episodes_per_s: if condition_s > 0.0 {
                condition_episodes / condition_s
            } else {
                0.0
            },
        },
        shard: None,
        episodes,
    })
}
