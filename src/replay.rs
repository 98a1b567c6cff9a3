//! Replaying a recorded trace through stiffness estimators: a `trace.csv` or `run.mcap` from
//! `run`, `simulate` or `grasp`, or any CSV with time, force and position columns.

use adaptigrip::core::{Sample, StiffnessEstimator};
use anyhow::{bail, Context};
use std::path::Path;

/// Accepted header names per quantity (first match wins), with the unit they imply.
/// `sample_time_s` first: in a trace of adaptigrip's, the sample's own clock, which the
/// estimator saw (`time_s` counts from contact).
const TIME: &[&str] = &["sample_time_s", "time_s", "time", "t"];
const FORCE: &[&str] = &["force_n", "force", "f"];
const POSITION: &[&str] = &["position_mm", "position", "x"];
const TRUTH: &[&str] = &["true_stiffness_n_per_mm", "stiffness_n_per_mm", "k"];
const VELOCITY: &[&str] = &["velocity_command_mm_s", "velocity_mm_s", "velocity", "v"];
/// The estimate the recorded run's own estimator made.
const ESTIMATE: &[&str] = &["stiffness_estimate_n_per_mm"];

/// A recorded trace.
#[derive(Debug, Clone, PartialEq)]
pub struct Log {
    /// The samples, in file order.
    pub samples: Vec<Sample>,
    /// The true stiffness per sample, when the file has it (simulated traces), in N/mm.
    pub true_stiffness_n_per_mm: Option<Vec<f64>>,
    /// The commanded velocity per sample, when the file has it, in mm/s.
    pub velocity_command_mm_s: Option<Vec<f64>>,
    /// The recorded run's own k̂ per sample, when the file has it, in N/mm: a replay of the
    /// same estimator over a trace that holds every sample it saw gives it again, bit for
    /// bit.
    pub recorded_estimate_n_per_mm: Option<Vec<f64>>,
}

fn column(headers: &csv::StringRecord, names: &[&str]) -> Option<usize> {
    names.iter().find_map(|n| {
        headers
            .iter()
            .position(|h| h.trim().eq_ignore_ascii_case(n))
    })
}

/// Reads `path`: an MCAP recording (a `run.mcap`, told by its `.mcap` extension or its
/// magic bytes; see [`read_mcap_log`]) or a CSV. Errors name the file, the line (of the file, counting the header as line
/// 1 and blank lines too) and the column of anything unusable: a missing column, a value
/// that is not a finite number, time that does not increase, a true stiffness that is not a
/// finite number > 0. An empty true-stiffness cell (hardware has no truth) makes the truth
/// unavailable for the whole trace.
pub fn read_log(path: &Path) -> anyhow::Result<Log> {
    let mcap_extension = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("mcap"));
    if mcap_extension || adaptigrip::recording::is_mcap_file(path) {
        return read_mcap_log(path);
    }
    let name = path.display();
    let bytes = std::fs::read(path).with_context(|| format!("cannot open {name}"))?;
    // The file line of a position: csv's own line count starts a record at the blank lines
    // before it, so count the newlines up to its first character, by a binary search in
    // their offsets (found once: the whole read stays linear in the file's length).
    let newlines: Vec<usize> = bytes
        .iter()
        .enumerate()
        .filter_map(|(i, &b)| (b == b'\n').then_some(i))
        .collect();
    let line_of = |position: &csv::Position| {
        let mut at = usize::try_from(position.byte())
            .unwrap_or(usize::MAX)
            .min(bytes.len());
        while at < bytes.len() && matches!(bytes[at], b'\n' | b'\r') {
            at += 1;
        }
        1 + newlines.partition_point(|&i| i < at)
    };
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(bytes.as_slice());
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
    let v = column(&headers, VELOCITY);
    let e = column(&headers, ESTIMATE);
    let mut velocity = Vec::new();
    let mut recorded = Vec::new();
    let mut samples = Vec::new();
    let mut truth = Vec::new();
    let mut record = csv::StringRecord::new();
    loop {
        // The line the next record starts on, if reading it fails.
        let next_line = line_of(reader.position());
        let more = reader.read_record(&mut record).map_err(|e| {
            let line = e.position().map(line_of).unwrap_or(next_line);
            anyhow::anyhow!("{name}: line {line} is not valid CSV: {e}")
        })?;
        if !more {
            break;
        }
        let line = record.position().map(line_of).unwrap_or(next_line);
        let number = |col: usize| -> anyhow::Result<f64> {
            let text = record.get(col).unwrap_or("");
            let v: f64 = text.parse().map_err(|_| {
                anyhow::anyhow!(
                    "{name}: line {line} column `{}`: \"{text}\" is not a number",
                    &headers[col]
                )
            })?;
            if !v.is_finite() {
                bail!(
                    "{name}: line {line} column `{}`: {v} is not finite",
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
                    "{name}: line {line}: time {} s does not increase (previous sample {} s)",
                    sample.time_s,
                    prev.time_s
                );
            }
        }
        samples.push(sample);
        if let Some(v) = v {
            velocity.push(number(v)?);
        }
        if let Some(e) = e {
            recorded.push(number(e)?);
        }
        if let Some(k) = k {
            // Empty cells (real hardware has no truth) make the truth unavailable.
            let text = record.get(k).unwrap_or("");
            truth.push(if text.is_empty() {
                None
            } else {
                let v = number(k)?;
                if v <= 0.0 {
                    bail!(
                        "{name}: line {line} column `{}`: {v} is not a stiffness > 0",
                        &headers[k]
                    );
                }
                Some(v)
            });
        }
    }
    if samples.len() < 2 {
        bail!("{name}: fewer than two samples");
    }
    let true_stiffness_n_per_mm = truth.iter().copied().collect::<Option<Vec<f64>>>();
    Ok(Log {
        samples,
        true_stiffness_n_per_mm: true_stiffness_n_per_mm.filter(|v| !v.is_empty()),
        velocity_command_mm_s: v.map(|_| velocity),
        recorded_estimate_n_per_mm: e.map(|_| recorded),
    })
}

/// Reads an MCAP recording of a run (`run.mcap`, as `simulate`, `grasp` and `run` write
/// it) as [`read_log`] reads its `trace.csv`: every row, the approach's first, at its
/// `sample_time_s`, with the same checks (finite numbers, increasing time, a true
/// stiffness > 0 where there is one); errors name the file, and the row by phase and
/// index.
pub fn read_mcap_log(path: &Path) -> anyhow::Result<Log> {
    let name = path.display();
    let run = adaptigrip::recording::read_run_mcap(path)?;
    let rows: Vec<(&str, usize, &adaptigrip::core::StepRecord)> = run
        .trace
        .approach
        .iter()
        .enumerate()
        .map(|(i, r)| ("approach", i, r))
        .chain(
            run.trace
                .records
                .iter()
                .enumerate()
                .map(|(i, r)| ("tracking", i, r)),
        )
        .collect();
    let mut samples: Vec<Sample> = Vec::with_capacity(rows.len());
    let mut truth = Vec::with_capacity(rows.len());
    for &(phase, i, r) in &rows {
        let at = || format!("{name}: {phase} row {i}");
        for (field, v) in [
            ("sample_time_s", r.sample_time_s),
            ("force_n", r.force_n),
            ("position_mm", r.position_mm),
            ("velocity_command_mm_s", r.velocity_command_mm_s),
            ("stiffness_estimate_n_per_mm", r.stiffness_estimate_n_per_mm),
        ] {
            if !v.is_finite() {
                bail!("{} `{field}`: {v} is not finite", at());
            }
        }
        if let Some(k) = r.true_stiffness_n_per_mm {
            if !(k.is_finite() && k > 0.0) {
                bail!(
                    "{} `true_stiffness_n_per_mm`: {k} is not a stiffness > 0",
                    at()
                );
            }
        }
        let sample = Sample::new(r.sample_time_s, r.force_n, r.position_mm);
        if let Some(prev) = samples.last() {
            if sample.time_s <= prev.time_s {
                bail!(
                    "{}: time {} s does not increase (previous sample {} s)",
                    at(),
                    sample.time_s,
                    prev.time_s
                );
            }
        }
        samples.push(sample);
        truth.push(r.true_stiffness_n_per_mm);
    }
    if samples.len() < 2 {
        bail!("{name}: fewer than two samples");
    }
    Ok(Log {
        samples,
        true_stiffness_n_per_mm: truth.into_iter().collect::<Option<Vec<f64>>>(),
        velocity_command_mm_s: Some(
            rows.iter()
                .map(|(_, _, r)| r.velocity_command_mm_s)
                .collect(),
        ),
        recorded_estimate_n_per_mm: Some(
            rows.iter()
                .map(|(_, _, r)| r.stiffness_estimate_n_per_mm)
                .collect(),
        ),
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
    use proptest::prelude::*;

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
        assert!(e.contains("line 3 column `force_n`"), "{e}");
        let (_d, p) = write("time_s,force_n,position_mm\n0,1,0\n0.01,NaN,0\n");
        assert!(read_log(&p).unwrap_err().to_string().contains("not finite"));
        let (_d, p) = write("time_s,force_n,position_mm\n0,1,0\n\n\n0.01,1,0\n0.02,x,0\n");
        let e = read_log(&p).unwrap_err().to_string();
        assert!(
            e.contains("line 6 column `force_n`"),
            "blank lines count: {e}"
        );
        let (_d, p) = write("time_s,force_n,position_mm\n0.02,1,0\n0.01,1,0\n");
        assert!(read_log(&p)
            .unwrap_err()
            .to_string()
            .contains("does not increase"));
    }

    /// A `.mcap` name is read as a recording: a file that is not one is refused as such,
    /// naming it.
    #[test]
    fn an_mcap_name_on_another_file_is_refused_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.mcap");
        std::fs::write(&p, "t,F,x\n0,1,0\n0.01,1,0\n").unwrap();
        let e = read_log(&p).unwrap_err().to_string();
        assert!(
            e.contains("is not an MCAP file") && e.contains("run.mcap"),
            "{e}"
        );
    }

    /// A trace's truth column: a simulated trace's cells are read, an empty column (real
    /// hardware) leaves the truth unavailable.
    #[test]
    fn truth_cells_are_read_or_absent() {
        let (_d, p) = write("t,F,x,k\n0,1,0,2.5\n0.01,1,0,2.5\n");
        assert_eq!(
            read_log(&p).unwrap().true_stiffness_n_per_mm,
            Some(vec![2.5, 2.5])
        );
        let (_d, p) = write("t,F,x,k\n0,1,0,\n0.01,1,0,\n");
        assert_eq!(read_log(&p).unwrap().true_stiffness_n_per_mm, None);
    }

    proptest! {
        /// Every bad truth cell (not a number, not finite, zero or negative), on any row
        /// and after any blank lines, is refused naming its file line and column.
        #[test]
        fn a_bad_truth_cell_is_refused_naming_its_line_and_column(
            rows in 2usize..12,
            bad_row in 0usize..12,
            blanks in proptest::collection::vec(0usize..3, 12),
            cell in prop_oneof![
                Just("NaN".to_string()),
                Just("inf".to_string()),
                Just("-inf".to_string()),
                Just("0".to_string()),
                Just("-0.0".to_string()),
                (-1e6f64..0.0).prop_map(|v| v.to_string()),
                "[a-z]{1,6}".prop_filter("a number", |s| s.parse::<f64>().is_err()),
            ],
        ) {
            let bad_row = bad_row % rows;
            let mut text = String::from("time_s,force_n,position_mm,true_stiffness_n_per_mm\n");
            let mut line = 1;
            let mut bad_line = 0;
            for (i, &blank) in blanks.iter().enumerate().take(rows) {
                for _ in 0..blank {
                    text.push('\n');
                    line += 1;
                }
                line += 1;
                let k = if i == bad_row {
                    bad_line = line;
                    cell.clone()
                } else {
                    "1.5".to_string()
                };
                text.push_str(&format!("{},1,0,{k}\n", i as f64 * 0.01));
            }
            let (_d, p) = write(&text);
            let e = read_log(&p).unwrap_err().to_string();
            let needle = format!("line {bad_line} column `true_stiffness_n_per_mm`");
            prop_assert!(e.contains(&needle), "{e} does not name {needle}");
        }
    }
}
