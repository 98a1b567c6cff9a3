//! Replaying a recorded trace through stiffness estimators: a `trace.csv` from `run`,
//! `simulate` or `grasp`, or any CSV with time, force and position columns.

use adaptigrip::core::{Sample, StiffnessEstimator};
use anyhow::{bail, Context};
use std::path::Path;

/// Accepted header names per quantity (first match wins), with the unit they imply.
const TIME: &[&str] = &["time_s", "time", "t"];
const FORCE: &[&str] = &["force_n", "force", "f"];
const POSITION: &[&str] = &["position_mm", "position", "x"];
const TRUTH: &[&str] = &["true_stiffness_n_per_mm", "stiffness_n_per_mm", "k"];

/// A recorded trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Log {
    /// The samples, in file order.
    pub samples: Vec<Sample>,
    /// The true stiffness per sample, when the file has it (simulated traces), in N/mm.
    pub true_stiffness_n_per_mm: Option<Vec<f64>>,
}

fn column(headers: &csv::StringRecord, names: &[&str]) -> Option<usize> {
    names.iter().find_map(|n| {
        headers
            .iter()
            .position(|h| h.trim().eq_ignore_ascii_case(n))
    })
}

/// Reads `path`. Errors name the file, the row and the column of anything unusable: a
/// missing column, a value that is not a finite number, time that does not increase.
pub fn read_log(path: &Path) -> anyhow::Result<Log> {
    let name = path.display();
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_path(path)
        .with_context(|| format!("cannot open {name}"))?;
    let headers = reader
        .headers()
        .with_context(|| format!("{name}: cannot read the header row"))?
        .clone();
    let find = |names: &[&str], what: &str| {
        column(&headers, names).with_context(|| {
            format!(
                "{name}: no {what} column (expected one of {}; found {})",
                names.join(", "),
                headers.iter().collect::<Vec<_>>().join(", ")
            )
        })
    };
    let (t, f, x) = (
        find(TIME, "time")?,
        find(FORCE, "force")?,
        find(POSITION, "position")?,
    );
    let k = column(&headers, TRUTH);
    let mut samples = Vec::new();
    let mut truth = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let row = i + 2;
        let record = record.with_context(|| format!("{name}: row {row} is not valid CSV"))?;
        let number = |col: usize| -> anyhow::Result<f64> {
            let text = record.get(col).unwrap_or("");
            let v: f64 = text.parse().map_err(|_| {
                anyhow::anyhow!(
                    "{name}: row {row} column `{}`: \"{text}\" is not a number",
                    &headers[col]
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "{name}: row {row} column `{}`: {v} is not finite",
                    &headers[col]
                );
            }
            Ok(v)
        };
        let sample = Sample::new(number(t)?, number(f)?, number(x)?);
        if let Some(prev) = samples.last() {
            let prev: &Sample = prev;
            if sample.time_s <= prev.time_s {
                bail!(
                    "{name}: row {row}: time {} s does not increase (previous row {} s)",
                    sample.time_s,
                    prev.time_s
                );
            }
        }
        samples.push(sample);
        if let Some(k) = k {
            // Empty cells (real hardware has no truth) make the truth unavailable.
            truth.push(record.get(k).and_then(|v| v.parse::<f64>().ok()));
        }
    }
    if samples.len() < 2 {
        bail!("{name}: fewer than two samples");
    }
    let true_stiffness_n_per_mm = truth.iter().copied().collect::<Option<Vec<f64>>>();
    Ok(Log {
        samples,
        true_stiffness_n_per_mm: true_stiffness_n_per_mm.filter(|v| !v.is_empty()),
    })
}

/// The estimates of a fresh `estimator` over the log.
pub fn replay(log: &Log, estimator: &mut dyn StiffnessEstimator) -> Vec<f64> {
    estimator.reset();
    log.samples.iter().map(|s| estimator.update(s)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.csv");
        std::fs::write(&path, text).unwrap();
        (dir, path)
    }

    #[test]
    fn columns_are_found_by_name_in_any_order() {
        let (_d, p) = write("x,t,F\n0.0,0.00,0.1\n0.1,0.01,0.2\n");
        let log = read_log(&p).unwrap();
        assert_eq!(log.samples.len(), 2);
        assert_eq!(log.samples[1].force_n, 0.2);
        assert_eq!(log.samples[1].position_mm, 0.1);
        assert!(log.true_stiffness_n_per_mm.is_none());
    }

    #[test]
    fn bad_files_are_refused_with_the_row_and_column() {
        let (_d, p) = write("time_s,force_n\n0,1\n");
        let e = read_log(&p).unwrap_err().to_string();
        assert!(e.contains("no position column"), "{e}");
        let (_d, p) = write("time_s,force_n,position_mm\n0,1,0\n0.01,abc,0\n");
        let e = read_log(&p).unwrap_err().to_string();
        assert!(e.contains("row 3 column `force_n`"), "{e}");
        let (_d, p) = write("time_s,force_n,position_mm\n0,1,0\n0.01,NaN,0\n");
        assert!(read_log(&p).unwrap_err().to_string().contains("not finite"));
        let (_d, p) = write("time_s,force_n,position_mm\n0.02,1,0\n0.01,1,0\n");
        assert!(read_log(&p)
            .unwrap_err()
            .to_string()
            .contains("does not increase"));
    }
}
