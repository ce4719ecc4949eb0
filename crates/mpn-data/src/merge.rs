//! Merging the parts of a sharded generation into one dataset directory.

use std::collections::HashMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::generate::{describe_config, finalize, prepare_dir, write_atomic, GenReport};
use crate::lock::DirLock;
use crate::manifest::{parse_strict, ShardEntry, ShardRecord};
use crate::shard::{parse_shard_name, read, shard_names, verified_shard};
use crate::{DataError, Result};

/// Merges the parts of a sharded generation: collects the shards recorded in each
/// directory of `parts` (all must belong to the same dataset), verifies them, copies them
/// into `out` (skipping shards `out` already holds complete) and writes the manifest.
/// Errors when a part holds a damaged shard or shards of another dataset, when two parts
/// disagree about a shard, or when shards are still missing afterwards.
pub fn merge(parts: &[PathBuf], out: &Path, force: bool) -> Result<GenReport> {
    let start = Instant::now();
    let mut found: Vec<(PathBuf, ShardRecord)> = Vec::new();
    for dir in parts {
        let mut names: Vec<String> = fs::read_dir(dir)
            .map_err(|e| DataError::io(dir, e))?
            .filter_map(|e| e.ok())
            .filter_map(|e| e.file_name().into_string().ok())
            .filter(|n| {
                matches!(parse_shard_name(n), Some((_, false))) && n.ends_with(".done.json")
            })
            .collect();
        names.sort();
        for name in names {
            let path = dir.join(&name);
            let rec: ShardRecord = parse_strict(&path, &read(&path)?)?;
            found.push((dir.clone(), rec));
        }
    }
    let Some((first_dir, first)) = found.first().cloned() else {
        return Err(DataError::InvalidArgument {
            what: "merge",
            message: format!("no shard records (shard-*.done.json) in {parts:?}"),
        });
    };
    let cfg = first.config.clone();
    cfg.validate()?;
    let mut chosen: HashMap<usize, (PathBuf, ShardEntry)> = HashMap::new();
    for (dir, rec) in &found {
        let path = dir.join(shard_names(rec.index).2);
        if rec.config != cfg {
            return Err(DataError::corrupt(
                &path,
                format!(
                    "belongs to {}, but {} belongs to {}",
                    describe_config(&rec.config),
                    first_dir.join(shard_names(first.index).2).display(),
                    describe_config(&cfg)
                ),
            ));
        }
        if let Some((other, e)) = chosen.get(&rec.index) {
            if *e != rec.shard {
                return Err(DataError::corrupt(
                    &path,
                    format!(
                        "disagrees with {} about shard {}",
                        other.display(),
                        rec.index
                    ),
                ));
            }
            continue;
        }
        chosen.insert(rec.index, (dir.clone(), rec.shard.clone()));
    }
    let mut indices: Vec<usize> = chosen.keys().copied().collect();
    indices.sort_unstable();
    let _lock = DirLock::acquire(out)?;
    prepare_dir(out, &cfg, force, &indices)?;
    let mut report = GenReport {
        shards_total: cfg.shard_count(),
        ..GenReport::default()
    };
    let mut known = HashMap::new();
    for k in indices {
        if let Some(e) = verified_shard(out, &cfg, k) {
            report.skipped.push(k);
            known.insert(k, e);
            continue;
        }
        let (dir, _) = &chosen[&k];
        let Some(e) = verified_shard(dir, &cfg, k) else {
            return Err(DataError::corrupt(
                dir.join(shard_names(k).0),
                "shard does not match its record (sha256, size or config); regenerate it",
            ));
        };
        let (file, sentences, record) = shard_names(k);
        write_atomic(out, &file, &read(&dir.join(&file))?)?;
        write_atomic(out, &sentences, &read(&dir.join(&sentences))?)?;
        write_atomic(out, &record, &read(&dir.join(&record))?)?;
        report.generated.push(k);
        report.episodes_generated += e.episodes;
        report.resampled += e.resampled;
        known.insert(k, e);
    }
    report.missing = finalize(out, &cfg, &known)?;
    report.manifest_written = report.missing.is_empty();
    report.seconds = start.elapsed().as_secs_f64();
    if !report.manifest_written {
        return Err(DataError::InvalidArgument {
            what: "merge",
            message: format!(
                "shards {:?} of {} are in none of the parts; generate them (e.g. with --shard) and merge again",
                report.missing,
                report.shards_total
            ),
        });
    }
    Ok(report)
}
