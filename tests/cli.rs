//! The `adaptigrip` binary end to end: JSON shapes, files written, errors reported.

use std::process::Command;

fn adaptigrip(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
        .args(args)
        .output()
        .expect("binary runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn json(args: &[&str]) -> serde_json::Value {
    let (ok, stdout, stderr) = adaptigrip(args);
    assert!(ok, "{args:?} failed: {stderr}");
    serde_json::from_str(&stdout).unwrap_or_else(|e| panic!("{args:?}: not JSON ({e}): {stdout}"))
}

#[test]
fn stability_json_gives_the_interval_and_minimum_norm() {
    let v = json(&["stability", "--json"]);
    let interval = v["interval"].as_array().unwrap();
    assert!((interval[0].as_f64().unwrap() - 0.6339746).abs() < 1e-7);
    assert!((interval[1].as_f64().unwrap() - 2.3660254).abs() < 1e-7);
    assert!((v["min_norm"].as_f64().unwrap() - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
}

#[test]
fn stability_with_a_delay_and_gains() {
    let zero = json(&["stability", "--json", "--delay-steps", "0"]);
    assert_eq!(zero, json(&["stability", "--json"]));
    let late = json(&["stability", "--json", "--delay-steps", "1"]);
    let lo = late["constant_eta_interval"][0].as_f64().unwrap();
    assert!((lo - 2.0).abs() < 1e-6, "{late}");
    assert_eq!(late["constant_eta_interval"][1], "inf"); // unbounded above
    let never = json(&["stability", "--json", "--delay-steps", "2"]);
    assert_eq!(never["stable"], false);
    let other = json(&[
        "stability",
        "--json",
        "--delay-steps",
        "3",
        "--gains",
        "0.4,0.05",
    ]);
    assert_eq!(other["stable"], true);
    let h2 = json(&["stability", "--json", "--gains", "h2"]);
    assert!(
        h2["noise_gain_at_eta_1"].as_f64().unwrap()
            < h2["paper"]["noise_gain_at_eta_1"].as_f64().unwrap()
    );
}

#[test]
fn stability_refuses_bad_delays_and_gains_naming_the_flag() {
    for (args, needle) in [
        (
            &["--delay-steps", "-1"][..],
            "`--delay-steps` must be a whole number in [0, 20]",
        ),
        (&["--delay-steps", "1e9"][..], "`--delay-steps`"),
        (&["--delay-steps", "x"][..], "`--delay-steps`"),
        (
            &["--gains", "nan,0.5"][..],
            "`--gains P` must be a finite number in (0, 10]",
        ),
        (
            &["--gains", "1,inf"][..],
            "`--gains I` must be a finite number in [0, 10]",
        ),
        (&["--gains", "1;0.5"][..], "`--gains` must be \"P,I\""),
        (
            &["--lag", "15"][..],
            "`--lag` must be DELAY_MS:BANDWIDTH_HZ",
        ),
        (
            &["--lag", "-1:20"][..],
            "--lag `DELAY_MS` must be a finite number in [0, 1000] ms",
        ),
        (&["--lag", "15:x"][..], "BANDWIDTH_HZ is not a number"),
        (&["--lag", "15:20", "--delay-steps", "1"][..], "use one"),
        (&["--gains", "lag"][..], "`--gains lag` needs --lag"),
    ] {
        let mut all = vec!["stability"];
        all.extend_from_slice(args);
        let (ok, _, stderr) = adaptigrip(&all);
        assert!(!ok, "{args:?}");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

#[test]
fn stability_on_a_rig_lag_labels_what_each_interval_certifies() {
    // The paper's gains on the rig preset's lag are unstable everywhere, the radius at
    // eta = 1 is still reported; the designed gains are stable there.
    let paper = json(&["stability", "--json", "--lag", "15:20"]);
    assert_eq!(paper["stable"], false);
    assert!(paper["spectral_radius_at_eta_1"].as_f64().unwrap() > 1.0);
    let designed = json(&["stability", "--json", "--lag", "15:20", "--gains", "lag"]);
    assert_eq!(designed["stable"], true);
    let r1 = designed["spectral_radius_at_eta_1"].as_f64().unwrap();
    assert!(
        r1 <= designed["design"]["nominal_spectral_radius"]
            .as_f64()
            .unwrap()
            + 1e-12
    );
    let lo = designed["constant_eta_interval"][0].as_f64().unwrap();
    assert!(lo < 0.5, "{designed}");
    // The whole-delay never-stable case reports its radius at eta = 1 (1.39 for the paper's
    // gains at D = 2), and the default output names its intervals by what they certify.
    let never = json(&["stability", "--json", "--delay-steps", "2"]);
    let r = never["spectral_radius_at_eta_1"].as_f64().unwrap();
    assert!((r - 1.39).abs() < 0.01, "{never}");
    let (ok, stdout, stderr) = adaptigrip(&["stability"]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains("time-varying contraction interval"),
        "{stdout}"
    );
    assert!(
        stdout.contains("constant-eta stable set (0.6250, inf)"),
        "{stdout}"
    );
    assert!(
        stdout.contains("smallest spectral radius 0.333333 at eta = 1.125000"),
        "{stdout}"
    );
}

#[test]
fn run_identify_needs_host_mode() {
    for mode in ["split", "onboard"] {
        let (ok, _, stderr) = adaptigrip(&[
            "run",
            "--emulated",
            "--combo",
            "lsm+pi",
            "--mode",
            mode,
            "--identify",
        ]);
        assert!(
            !ok && stderr.contains("--identify") && stderr.contains("--mode host"),
            "{mode}: {stderr}"
        );
    }
}

#[test]
fn bench_table_names_pi_h2() {
    let (ok, stdout, stderr) =
        adaptigrip(&["bench", "--combos", "oracle:1+pi:h2", "--duration", "16"]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("oracle:1+pi:h2"), "{stdout}");
}

#[test]
fn stability_plot_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("norm.svg");
    let (ok, _, stderr) = adaptigrip(&["stability", "--plot", path.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    assert!(std::fs::read_to_string(&path).unwrap().starts_with("<svg"));
}

#[test]
fn simulate_json_and_output_files() {
    let dir = tempfile::tempdir().unwrap();
    let v = json(&[
        "simulate",
        "--object",
        "linear_1",
        "--combo",
        "lsm+pi",
        "--duration",
        "16",
        "--json",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    for key in [
        "object",
        "combo",
        "asymptotic_error_n",
        "probing_time_s",
        "max_force_n",
        "conditions",
    ] {
        assert!(!v[key].is_null(), "missing {key} in {v}");
    }
    assert_eq!(v["conditions"]["duration_s"], 16.0);
    for file in ["trace.csv", "force.svg", "stiffness.svg", "rmse.svg"] {
        assert!(dir.path().join(file).exists(), "{file} not written");
    }
    let csv = std::fs::read_to_string(dir.path().join("trace.csv")).unwrap();
    let phases: Vec<&str> = csv
        .lines()
        .skip(1)
        .filter_map(|l| l.rsplit(',').next())
        .collect();
    assert_eq!(phases.iter().filter(|p| **p == "tracking").count(), 1600);
    // The approach's rows first (every sample the estimator saw), then the tracking rows.
    let approach = phases.iter().take_while(|p| **p == "approach").count();
    assert!(
        approach > 0 && approach + 1600 == phases.len(),
        "{approach}"
    );
    assert!(csv.starts_with("time_s,force_n,target_force_n"));
}

/// A directory holding `simulate --out` of `combo` on `object` for 8 s (its `trace.csv`).
fn simulated_trace(object: &str, combo: &str) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let (ok, _, stderr) = adaptigrip(&[
        "simulate",
        "--object",
        object,
        "--combo",
        combo,
        "--duration",
        "8",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    dir
}

/// `replay` over a simulated run's trace.csv gives the run's own estimator's k̂ again, bit
/// for bit (the file holds the approach's samples and each sample's own clock), and says
/// so; another estimator does not.
#[test]
fn replay_reproduces_the_recorded_estimate_bit_for_bit() {
    for (combo, own) in [("lsm+pi", "lsm"), ("kalman+pi", "kalman")] {
        let dir = simulated_trace("tofu", combo);
        let v = json(&[
            "replay",
            "--log",
            dir.path().join("trace.csv").to_str().unwrap(),
            "--estimators",
            "lsm,kalman",
            "--json",
        ]);
        for r in v["estimators"].as_array().unwrap() {
            let same = r["name"] == own;
            assert_eq!(r["identical_to_recorded"], same, "{combo}: {r}");
        }
    }
}

/// `replay` reads a run's `run.mcap` as it reads its `trace.csv` (by the extension, or by
/// the magic bytes under another name) and gives the same result, bit for bit.
#[test]
fn replay_gives_the_same_result_on_run_mcap_as_on_trace_csv() {
    let dir = simulated_trace("tofu", "lsm+pi");
    let replay = |file: &std::path::Path| {
        let mut v = json(&[
            "replay",
            "--log",
            file.to_str().unwrap(),
            "--estimators",
            "lsm,kalman",
            "--json",
        ]);
        assert_eq!(v["log"], file.to_str().unwrap());
        v.as_object_mut().unwrap().remove("log");
        v
    };
    let csv = replay(&dir.path().join("trace.csv"));
    let mcap = replay(&dir.path().join("run.mcap"));
    assert_eq!(csv, mcap);
    assert_eq!(
        mcap["estimators"][0]["identical_to_recorded"], true,
        "{mcap}"
    );
    let renamed = dir.path().join("recording.bin");
    std::fs::copy(dir.path().join("run.mcap"), &renamed).unwrap();
    assert_eq!(replay(&renamed), csv);
    // A damaged recording is refused naming the file.
    let bytes = std::fs::read(dir.path().join("run.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (ok, _, stderr) = adaptigrip(&["replay", "--log", cut.to_str().unwrap()]);
    assert!(!ok && stderr.contains("cut.mcap"), "{stderr}");
}

/// `simulate --out` writes a `run.mcap` beside `trace.csv` that the recording reader reads
/// with the right counts, the metadata of the run and the same rows, bit for bit.
#[test]
fn simulate_out_writes_a_run_mcap_with_the_trace_rows() {
    let dir = simulated_trace("tomato", "lsm+pi");
    let run = adaptigrip::recording::read_run_mcap(&dir.path().join("run.mcap")).unwrap();
    assert_eq!(run.trace.records.len(), 800);
    assert!(!run.trace.approach.is_empty());
    assert_eq!(run.trace.period_s, 0.01);
    assert_eq!(run.schemas, 5);
    let topics: Vec<&str> = run.channels.iter().map(|c| c.topic.as_str()).collect();
    assert_eq!(
        topics,
        ["/force", "/position", "/stiffness", "/command", "/events"]
    );
    let rows = (run.trace.approach.len() + run.trace.records.len()) as u64;
    for c in &run.channels[..4] {
        assert_eq!(c.messages, rows, "{c:?}");
        assert_eq!(
            (c.schema_encoding.as_str(), c.message_encoding.as_str()),
            ("jsonschema", "json")
        );
    }
    let kinds: Vec<&str> = run.events.iter().map(|e| e.kind.as_str()).collect();
    assert_eq!(kinds, ["run_start", "contact", "run_end"]);
    let m = &run.metadata;
    assert_eq!(
        (m.source.as_str(), m.combination.as_str()),
        ("simulate", "lsm+pi")
    );
    assert_eq!(m.object.as_deref(), Some("tomato"));
    assert_eq!(m.conditions.as_ref().unwrap()["duration_s"], 8.0);
    assert_eq!(m.model_sha256, None, "no LSTM ran");
    assert_eq!(m.adaptigrip_version, env!("CARGO_PKG_VERSION"));
    // The same rows as trace.csv (whose numbers read back exactly too).
    let csv = std::fs::read_to_string(dir.path().join("trace.csv")).unwrap();
    let csv_rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(csv_rows.len() as u64, rows);
    for (row, r) in csv_rows.iter().zip(run.rows()) {
        let cell = |i: usize| row[i].parse::<f64>().unwrap().to_bits();
        assert_eq!(cell(1), r.force_n.to_bits());
        assert_eq!(cell(3), r.position_mm.to_bits());
        assert_eq!(cell(5), r.stiffness_estimate_n_per_mm.to_bits());
        assert_eq!(cell(8), r.sample_time_s.to_bits());
    }
    // An lstm run records the model's hash.
    let lstm = simulated_trace("tomato", "lstm+pi");
    let run = adaptigrip::recording::read_run_mcap(&lstm.path().join("run.mcap")).unwrap();
    let sha = run.metadata.model_sha256.unwrap();
    assert_eq!(sha.len(), 64, "{sha}");
    let shipped: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string("models/lstm.json").unwrap()).unwrap();
    assert_eq!(shipped["model_sha256"], sha.as_str());
}

#[test]
fn bench_json_shape_and_determinism() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("s.toml");
    std::fs::write(
        &scenario,
        "[conditions]\nduration_s = 16\n[[object]]\nname = \"a\"\nmodel = \"linear\"\nstiffness_n_per_mm = 0.4\n[[object]]\nname = \"b\"\nmodel = \"generalized\"\nseed = 3\n",
    )
    .unwrap();
    let args = [
        "bench",
        "--objects",
        scenario.to_str().unwrap(),
        "--combos",
        "lsm+pi,fixed:2+pi",
        "--seeds",
        "2",
        "--json",
    ];
    let first = json(&args);
    let second = json(&args);
    assert_eq!(first, second, "same seeds, same results");
    assert_eq!(first["rows"].as_array().unwrap().len(), 4);
    assert_eq!(first["averages"].as_array().unwrap().len(), 2);
    for key in [
        "object",
        "combo",
        "asymptotic_error_n",
        "probing_time_s",
        "max_force_n",
    ] {
        assert!(!first["rows"][0][key].is_null(), "rows lack {key}");
    }
    assert_eq!(first["conditions"]["duration_s"], 16.0);
}

#[test]
fn bench_seeds_give_intervals_and_the_noise_floor_in_json_and_table() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("s.toml");
    std::fs::write(
        &scenario,
        "[conditions]\nduration_s = 8\nforce_noise_n = 0.03\n[[object]]\nname = \"a\"\nmodel = \"linear\"\nstiffness_n_per_mm = 0.4\n[[object]]\nname = \"b\"\nmodel = \"generalized\"\nseed = 3\n",
    )
    .unwrap();
    let file = scenario.to_str().unwrap();
    let v = json(&[
        "bench",
        "--objects",
        file,
        "--combos",
        "lsm+pi,lstm+pi",
        "--seeds",
        "3",
        "--json",
    ]);
    assert_eq!(v["seeds"], 3);
    assert_eq!(v["noise_floor_n"], 0.03);
    for row in v["rows"].as_array().unwrap() {
        for key in ["asymptotic_error_ci95_n", "probing_time_ci95_s"] {
            assert!(row[key].as_f64().unwrap() >= 0.0, "rows lack {key}: {row}");
        }
    }
    for average in v["averages"].as_array().unwrap() {
        for key in [
            "asymptotic_error_n",
            "asymptotic_error_ci95_n",
            "probing_time_ci95_s",
            "asymptotic_error_floor_multiple",
        ] {
            assert!(
                average[key].as_f64().unwrap() >= 0.0,
                "averages lack {key}: {average}"
            );
        }
        let multiple = average["asymptotic_error_floor_multiple"].as_f64().unwrap();
        let error = average["asymptotic_error_n"].as_f64().unwrap();
        assert!((multiple - error / 0.03).abs() < 1e-9);
    }
    let (ok, stdout, stderr) = adaptigrip(&[
        "bench",
        "--objects",
        file,
        "--combos",
        "lsm+pi",
        "--seeds",
        "2",
    ]);
    assert!(ok, "{stderr}");
    assert!(
        stdout.contains('±') && stdout.contains("× floor"),
        "{stdout}"
    );
    assert!(
        stdout.contains("noise floor 0.03 N") && stdout.contains("wall time"),
        "{stdout}"
    );
    // The native LSTM and ONNX Runtime give the same table up to float noise.
    let args = |runtime| {
        vec![
            "bench",
            "--objects",
            file,
            "--combos",
            "lstm+pi",
            "--json",
            "--lstm-runtime",
            runtime,
        ]
    };
    let native = json(&args("native"));
    let onnx = json(&args("onnx"));
    for (a, b) in native["rows"]
        .as_array()
        .unwrap()
        .iter()
        .zip(onnx["rows"].as_array().unwrap())
    {
        let (a, b) = (
            a["asymptotic_error_n"].as_f64().unwrap(),
            b["asymptotic_error_n"].as_f64().unwrap(),
        );
        assert!((a - b).abs() < 0.05 * b, "{a} vs {b}");
    }
}

#[test]
fn bench_conditions_rig_runs_every_object_and_bad_presets_are_named() {
    let v = json(&[
        "bench",
        "--conditions",
        "rig",
        "--combos",
        "lsm+pi",
        "--duration",
        "4",
        "--json",
    ]);
    assert_eq!(v["rows"].as_array().unwrap().len(), 14, "all 14 objects");
    assert_eq!(v["conditions"]["backlash_mm"], 0.03);
    assert_eq!(v["noise_floor_n"], 0.05);
    let (ok, _, stderr) = adaptigrip(&["bench", "--conditions", "lab", "--combos", "lsm+pi"]);
    assert!(!ok);
    assert!(
        stderr.contains("--conditions")
            && stderr.contains("\"lab\"")
            && stderr.contains("default, rig"),
        "{stderr}"
    );
}

#[test]
fn bench_table_has_an_average_row() {
    let (ok, stdout, stderr) =
        adaptigrip(&["bench", "--combos", "oracle:1+pi", "--duration", "16"]);
    assert!(ok, "{stderr}");
    assert!(stdout.lines().any(|l| l.starts_with("Average")), "{stdout}");
    for name in adaptigrip::plants::library::paper_objects()
        .iter()
        .map(|o| o.name.clone())
    {
        assert!(
            stdout.contains(&name),
            "default bench lacks {name}: {stdout}"
        );
    }
}

#[test]
fn grasp_json_shape_and_files() {
    let dir = tempfile::tempdir().unwrap();
    let v = json(&[
        "grasp",
        "--names",
        "water_balloon,cake",
        "--combos",
        "lsm+pi,fixed:5+pi",
        "--json",
        "--out",
        dir.path().to_str().unwrap(),
    ]);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4);
    for key in [
        "object",
        "combo",
        "slipped",
        "damaged",
        "peak_force_n",
        "rmse_n",
    ] {
        assert!(!rows[0][key].is_null(), "rows lack {key}: {v}");
    }
    assert_eq!(rows[0]["object"], "water_balloon");
    assert_eq!(rows[1]["combo"], "fixed:5+pi");
    for run in ["water_balloon/lsm_pi", "cake/fixed_5_pi"] {
        let run = dir.path().join(run);
        assert!(run.join("trace.csv").exists() && run.join("grasp.svg").exists());
        let recorded = adaptigrip::recording::read_run_mcap(&run.join("run.mcap")).unwrap();
        assert_eq!(recorded.metadata.source, "grasp");
        assert!(!recorded.trace.records.is_empty());
        let end = recorded.events.last().unwrap();
        assert_eq!(end.kind.as_str(), "run_end");
        assert!(end.data["grasp"]["slipped"].is_boolean(), "{end:?}");
    }
}

#[test]
fn replay_runs_estimators_over_a_recorded_trace() {
    let dir = simulated_trace("tomato", "lsm+pi");
    let plot = dir.path().join("replay.svg");
    let v = json(&[
        "replay",
        "--log",
        dir.path().join("trace.csv").to_str().unwrap(),
        "--estimators",
        "lsm,kalman",
        "--plot",
        plot.to_str().unwrap(),
        "--json",
    ]);
    // Every row, the approach's too: every sample the run's estimator saw.
    let rows = std::fs::read_to_string(dir.path().join("trace.csv"))
        .unwrap()
        .lines()
        .count()
        - 1;
    assert!(rows > 800, "{rows}");
    assert_eq!(v["samples"], rows);
    let rows = v["estimators"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for r in rows {
        let median = r["median_n_per_mm"].as_f64().unwrap();
        assert!(median > 0.05 && median < 8.0, "{r}");
        assert!(r["mean_loss"].as_f64().unwrap() < 5.0, "{r}");
    }
    assert!(std::fs::read_to_string(&plot).unwrap().starts_with("<svg"));
}

#[test]
fn grasp_refuses_unknown_names_and_ungraspable_objects() {
    let (ok, _, stderr) = adaptigrip(&["grasp", "--names", "no_such_thing"]);
    assert!(
        !ok && stderr.contains("no object \"no_such_thing\""),
        "{stderr}"
    );
    let (ok, _, stderr) = adaptigrip(&["grasp", "--names", "tomato"]);
    assert!(
        !ok && stderr.contains("\"tomato\"") && stderr.contains("mass_kg"),
        "{stderr}"
    );
    let (ok, _, stderr) = adaptigrip(&["grasp", "--lift-acceleration", "20"]);
    assert!(!ok && stderr.contains("lift.acceleration_m_s2"), "{stderr}");
}

#[test]
fn bad_inputs_fail_with_messages_that_say_where() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = dir.path().join("bad.toml");
    std::fs::write(
        &scenario,
        "[[object]]\nname = \"jelly\"\nmodel = \"linear\"\nstiffness_n_per_mm = nan\n",
    )
    .unwrap();
    let (ok, _, stderr) = adaptigrip(&[
        "simulate",
        "--objects",
        scenario.to_str().unwrap(),
        "--object",
        "jelly",
        "--combo",
        "lsm+pi",
    ]);
    assert!(!ok);
    assert!(
        stderr.contains("bad.toml")
            && stderr.contains("object \"jelly\"")
            && stderr.contains("stiffness_n_per_mm"),
        "{stderr}"
    );

    let (ok, _, stderr) = adaptigrip(&["simulate", "--object", "nope", "--combo", "lsm+pi"]);
    assert!(!ok && stderr.contains("no object \"nope\""), "{stderr}");

    let (ok, _, stderr) = adaptigrip(&["simulate", "--object", "linear_1", "--combo", "lsm+magic"]);
    assert!(!ok && stderr.contains("unknown controller"), "{stderr}");

    let (ok, _, stderr) =
        adaptigrip(&["simulate", "--object", "linear_1", "--combo", "fixed:-1+pi"]);
    assert!(!ok && stderr.contains("fixed"), "{stderr}");
}

/// Settings outside their documented range are refused before anything runs, with the
/// flag or key and the range (a run that would never end is refused at once, not run).
#[test]
fn out_of_range_settings_are_refused_with_the_range() {
    let refused = |args: &[&str], needles: &[&str]| {
        let (ok, stdout, stderr) = adaptigrip(args);
        assert!(!ok, "{args:?} ran: {stdout}");
        for n in needles {
            assert!(stderr.contains(n), "{args:?}: no {n:?} in {stderr}");
        }
        assert!(!stdout.contains("null"), "{args:?}: {stdout}");
    };
    let simulate = ["simulate", "--object", "linear_1", "--combo", "lsm+pi"];
    let with = |extra: &[&'static str]| -> Vec<&'static str> {
        simulate.iter().chain(extra).copied().collect()
    };
    refused(
        &with(&["--duration", "1e9"]),
        &["--duration", "(0, 3600] s", "got 1e9"],
    );
    refused(
        &with(&["--duration", "nan"]),
        &["--duration", "(0, 3600] s", "got NaN"],
    );
    refused(
        &with(&["--duration", "0.05"]),
        &["--duration", "at least 10"],
    );
    refused(
        &["bench", "--combos", "lsm+pi", "--duration", "1e9"],
        &["--duration", "(0, 3600] s"],
    );
    refused(
        &["bench", "--combos", "lsm+pi", "--seeds", "1000000"],
        &["--seeds", "[1, 1000]"],
    );
    // A negative or fractional count is told the range too, not only "a whole number".
    for seeds in ["-3", "2.5", "0"] {
        refused(
            &["bench", "--combos", "lsm+pi", "--seeds", seeds],
            &["--seeds", "must be a whole number in [1, 1000]"],
        );
    }
    // A lag longer than a design covers: refused by mpc:lag as by pi:lag, in ms and periods.
    for combo in ["lsm+pi:lag:1000:1e5", "lsm+mpc:lag:1000:1e5"] {
        refused(
            &["simulate", "--object", "linear_1", "--combo", combo],
            &["the lag's delay, 1000 ms, is 100 periods of 10 ms"],
        );
    }
    refused(
        &["grasp", "--duration", "1e9"],
        &["--duration", "(0, 3600] s"],
    );
    for combo in ["fixed:1e-308+pi", "fixed:1e200+pi", "oracle:1e-308+pi"] {
        refused(
            &["simulate", "--object", "linear_1", "--combo", combo],
            &[combo, "must be a finite number in"],
        );
    }

    let dir = tempfile::tempdir().unwrap();
    let files = [
        ("[conditions]\nperiod_s = 10\nduration_s = 5\n", "[conditions] key `period_s`", "[1e-4, 1] s"),
        ("[conditions]\nperiod_s = 1e-9\n", "[conditions] key `period_s`", "[1e-4, 1] s"),
        ("[conditions]\nduration_s = 1e9\n", "[conditions] key `duration_s`", "(0, 3600] s"),
        ("[conditions]\nposition_quantum_mm = 1e308\n", "key `position_quantum_mm`", "[0, 1] mm"),
        ("[reference]\nlow_n = 1e308\nhigh_n = 1e308\n", "[reference] key `low_n`", "(0, 1e4] N"),
        ("[reference]\nkind = \"sine\"\nmean_n = 3\nperiod_s = 1e-308\n", "[reference] key `period_s`", "[1e-4, 3600] s"),
        ("[[object]]\nname = \"steel\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1e200\n", "object \"steel\" key `stiffness_n_per_mm`", "[1e-9, 1e9] N/mm"),
        ("[[object]]\nname = \"steel\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1e11\n", "object \"steel\" key `stiffness_n_per_mm`", "[1e-9, 1e9] N/mm"),
        ("[[object]]\nname = \"steel\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1\ndrift_mm = 1e308\ndrift_period_s = 3\n", "key `drift_mm`", "(0, 10] mm"),
        ("[[object]]\nname = \"steel\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1\nfriction_mu = 1e-308\n", "key `friction_mu`", "[0.01, 10]"),
    ];
    for (i, (text, place, range)) in files.iter().enumerate() {
        let path = dir.path().join(format!("s{i}.toml"));
        std::fs::write(
            &path,
            format!(
                "{text}[[object]]\nname = \"ok\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1\n"
            ),
        )
        .unwrap();
        let file = path.to_str().unwrap();
        refused(
            &["bench", "--objects", file, "--combos", "lsm+pi", "--json"],
            &[file, place, range],
        );
        refused(
            &[
                "simulate",
                "--objects",
                file,
                "--object",
                "ok",
                "--combo",
                "lsm+pi",
                "--json",
            ],
            &[file, place, range],
        );
    }
}

/// The stiffest and softest objects of the range run to the end with finite metrics: the
/// series-fingertip solve holds over the whole stiffness range.
#[test]
fn the_stiffness_range_runs_end_to_end_with_finite_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("extremes.toml");
    std::fs::write(
        &path,
        "[conditions]\nduration_s = 16\n[[object]]\nname = \"stiffest\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1e9\n[[object]]\nname = \"stiff-hertz\"\nmodel = \"hertz\"\nk_n_per_mm1_5 = 1e9\n[[object]]\nname = \"stiff-tip\"\nmodel = \"linear\"\nstiffness_n_per_mm = 1e9\nfingertip_n_per_mm = 100\n",
    )
    .unwrap();
    let v = json(&[
        "bench",
        "--objects",
        path.to_str().unwrap(),
        "--combos",
        "lsm+pi,fixed:1e9+pi,fixed:1e-9+pi",
        "--json",
    ]);
    for row in v["rows"].as_array().unwrap() {
        for key in [
            "asymptotic_error_n",
            "probing_time_s",
            "max_force_n",
            "overshoot_n",
        ] {
            assert!(row[key].as_f64().is_some_and(f64::is_finite), "{row}");
        }
    }
    for a in v["averages"].as_array().unwrap() {
        assert!(
            a["asymptotic_error_n"].as_f64().is_some_and(f64::is_finite),
            "{a}"
        );
        assert!(
            a["probing_time_s"].as_f64().is_some_and(f64::is_finite),
            "{a}"
        );
    }
}

#[test]
fn gen_data_is_the_same_bytes_for_the_same_seed() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a");
    let b = dir.path().join("b");
    let c = dir.path().join("c");
    for (out, seed) in [(&a, "5"), (&b, "5"), (&c, "6")] {
        let (ok, _, stderr) = adaptigrip(&[
            "gen-data",
            "--train",
            "6",
            "--val",
            "3",
            "--seed",
            seed,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(ok, "{stderr}");
    }
    for file in [
        "train_force_n.npy",
        "train_position_mm.npy",
        "train_lsm_n_per_mm.npy",
        "val_stiffness_n_per_mm.npy",
        "manifest.json",
    ] {
        let read = |d: &std::path::Path| std::fs::read(d.join(file)).unwrap();
        assert_eq!(read(&a), read(&b), "{file} differs for the same seed");
        if file.ends_with(".npy") {
            assert_ne!(read(&a), read(&c), "{file} is the same for another seed");
        }
    }
    // numpy's header: a 6 x 2000 float32 array in C order.
    let header = std::fs::read(a.join("train_force_n.npy")).unwrap();
    let text = String::from_utf8_lossy(&header[..128]);
    assert!(
        text.contains("'descr': '<f4'") && text.contains("'shape': (6, 2000)"),
        "{text}"
    );
}

#[test]
fn eval_estimators_json_shape() {
    let v = json(&[
        "eval-estimators",
        "--count",
        "4",
        "--seed",
        "9",
        "--estimators",
        "lsm,kalman,lstm",
        "--json",
    ]);
    assert_eq!(v["sequences"], 4);
    let estimators = v["estimators"].as_array().unwrap();
    assert_eq!(estimators.len(), 3);
    for e in estimators {
        assert!(
            e["mean_loss"].as_f64().unwrap().is_finite() && e["var_loss"].as_f64().unwrap() >= 0.0,
            "{e}"
        );
    }
    assert!(estimators[2]["params"].as_u64().unwrap() > 0);
    assert!(estimators[0]["params"].is_null());
}

/// Fresh sequences across the generator families: scored per family (each family's count
/// among the sequences, on every axis), recorded in the source, and a bad list refused naming
/// the term or the axis left empty.
#[test]
fn eval_estimators_scores_each_generator_family() {
    let v = json(&[
        "eval-estimators",
        "--count",
        "40",
        "--seed",
        "9",
        "--families",
        "all,-law:hysteresis",
        "--estimators",
        "lsm",
        "--json",
    ]);
    assert_eq!(
        v["source"]["families"].as_str().unwrap().split(',').count(),
        15
    );
    let families = v["estimators"][0]["families"].as_array().unwrap();
    for axis in ["profile", "law", "drift", "start"] {
        let of_axis: Vec<&serde_json::Value> = families
            .iter()
            .filter(|f| f["family"].as_str().unwrap().starts_with(axis))
            .collect();
        let total: u64 = of_axis
            .iter()
            .map(|f| f["sequences"].as_u64().unwrap())
            .sum();
        assert_eq!(total, 40, "{axis}: {of_axis:?}");
        for f in of_axis {
            let (mean, median, p90) = (
                f["mean_loss"].as_f64().unwrap(),
                f["median_loss"].as_f64().unwrap(),
                f["p90_loss"].as_f64().unwrap(),
            );
            assert!(mean.is_finite() && median >= 0.0 && p90 >= median, "{f}");
        }
    }
    assert!(!families.iter().any(|f| f["family"] == "law:hysteresis"));
    // Each family alone: one row for the paper generator, one per other family, each scored
    // on sequences of its own.
    let v = json(&[
        "eval-estimators",
        "--each-family",
        "--count",
        "6",
        "--families",
        "paper,law:bump,drift",
        "--estimators",
        "lsm",
        "--json",
    ]);
    let rows = v["each_family"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["family"].as_str().unwrap()).collect();
    assert_eq!(
        names,
        [
            "paper",
            "law:bump",
            "drift:fast",
            "drift:slow",
            "drift:creep"
        ]
    );
    let losses: Vec<f64> = rows
        .iter()
        .map(|r| r["estimators"][0]["mean_loss"].as_f64().unwrap())
        .collect();
    for (i, a) in losses.iter().enumerate() {
        assert!(a.is_finite());
        assert!(losses[i + 1..].iter().all(|b| b != a), "{losses:?}");
    }
    for (list, named) in [
        ("law:soft", "law:soft"),
        ("all,-law", "law axis"),
        ("", "empty"),
    ] {
        for command in [
            &["eval-estimators", "--families", list][..],
            &["gen-data", "--families", list, "--out", "/nonexistent/x"],
        ] {
            let (ok, _, stderr) = adaptigrip(command);
            assert!(!ok && stderr.contains(named), "{command:?}: {stderr}");
        }
    }
}

/// Fresh closed-loop sequences on physical objects: scored, the fractions recorded, and a
/// fraction outside [0, 1] refused naming its flag.
#[test]
fn eval_estimators_scores_physical_closed_loop_sequences() {
    let v = lsm_on_closed_loop(&["--physical-fraction", "1"]);
    assert_eq!(v["source"]["physical_fraction"], 1.0, "{v}");
    assert!(
        v["estimators"][0]["mean_loss"]
            .as_f64()
            .unwrap()
            .is_finite(),
        "{v}"
    );
    let (ok, _, stderr) = adaptigrip(&[
        "eval-estimators",
        "--count",
        "4",
        "--physical-fraction",
        "2",
    ]);
    assert!(!ok && stderr.contains("--physical-fraction"), "{stderr}");
}

/// `eval-estimators --json` of the LSM on 4 fresh closed-loop sequences, with `extra` flags.
fn lsm_on_closed_loop(extra: &[&str]) -> serde_json::Value {
    let mut args = vec![
        "eval-estimators",
        "--count",
        "4",
        "--closed-loop-fraction",
        "1",
        "--estimators",
        "lsm",
        "--json",
    ];
    args.extend_from_slice(extra);
    json(&args)
}

/// Fresh sequences driven by a loop estimator are other sequences (the LSM scores
/// differently on a loop its k̂ kept stable and on one it did not), and the source names it.
#[test]
fn eval_estimators_scores_sequences_a_loop_estimator_drove() {
    let lsm_loss = |driver: &str| {
        let v = lsm_on_closed_loop(&["--loop-estimator", driver, "--loop-estimator-fraction", "1"]);
        assert_eq!(v["source"]["loop_estimator"], driver, "{v}");
        v["estimators"][0]["mean_loss"].as_f64().unwrap()
    };
    let (stable, unstable) = (lsm_loss("oracle:1"), lsm_loss("oracle:0.25"));
    assert!(stable.is_finite() && unstable.is_finite() && stable != unstable);
    let stepped = lsm_on_closed_loop(&["--contact-step-fraction", "1"]);
    assert_eq!(stepped["source"]["contact_step_fraction"], 1.0, "{stepped}");
    let (ok, _, stderr) =
        adaptigrip(&["eval-estimators", "--count", "4", "--loop-estimator", "lsm"]);
    assert!(!ok && stderr.contains("--closed-loop-fraction"), "{stderr}");
}

#[test]
fn lstm_and_kalman_combos_run_in_simulate() {
    for combo in ["lstm+pi", "kalman+pi", "lsm+mpc", "none+mifren"] {
        let v = json(&[
            "simulate",
            "--object",
            "generalized_2",
            "--combo",
            combo,
            "--duration",
            "16",
            "--json",
        ]);
        assert!(
            v["asymptotic_error_n"].as_f64().unwrap().is_finite(),
            "{combo}: {v}"
        );
    }
}

#[test]
fn objects_toml_round_trips_through_the_scenario_reader() {
    let (ok, stdout, stderr) = adaptigrip(&["objects", "--toml"]);
    assert!(ok, "{stderr}");
    let parsed =
        adaptigrip::plants::scenario::Scenario::from_toml(&stdout, "objects.toml").unwrap();
    assert_eq!(
        parsed.objects,
        adaptigrip::plants::library::library_scenario().objects
    );
    assert!(
        parsed.object("cup_with_weight").is_some()
            && parsed.object("doll").unwrap().drift.is_some()
    );
}

#[test]
fn check_model_json_reports_both_estimators_within_tolerance() {
    let v = json(&[
        "check-model",
        "--model",
        "models/lstm.onnx",
        "--fixture",
        "models/fixture.json",
        "--json",
    ]);
    for key in ["ort", "native"] {
        let e = v[key]["max_rel_error"].as_f64().unwrap();
        assert!(e <= 1e-4, "{key}: {e}");
        assert!(v[key]["steps"].as_u64().unwrap() >= 900);
    }
}

#[test]
fn export_native_writes_the_committed_blob() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("m.bin");
    let (ok, stdout, stderr) = adaptigrip(&[
        "export-native",
        "--model",
        "models/lstm.onnx",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(stdout.contains("53699 parameters"), "{stdout}");
    assert!(std::fs::read(&out).unwrap() == std::fs::read("models/lstm.bin").unwrap());
}

/// A copy of the shipped model whose metadata `edit` changed, in a fresh directory.
fn model_copy(edit: impl Fn(&mut serde_json::Value)) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let onnx = dir.path().join("lstm.onnx");
    std::fs::copy("models/lstm.onnx", &onnx).unwrap();
    let mut meta: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string("models/lstm.json").unwrap()).unwrap();
    edit(&mut meta);
    std::fs::write(onnx.with_extension("json"), meta.to_string()).unwrap();
    (dir, onnx)
}

#[test]
fn check_model_and_lstm_path_refuse_metadata_that_does_not_describe_the_model() {
    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let edits: [(&str, Edit); 7] = [
        (
            "model_sha256",
            Box::new(|m| m["model_sha256"] = "0".repeat(64).into()),
        ),
        (
            "model_sha256",
            Box::new(|m| {
                m.as_object_mut().unwrap().remove("model_sha256");
            }),
        ),
        (
            "model_file",
            Box::new(|m| m["model_file"] = "x.onnx".into()),
        ),
        (
            "inputs.h0",
            Box::new(|m| m["inputs"]["h0"] = serde_json::json!([3, 1, 64])),
        ),
        (
            "outputs",
            Box::new(|m| {
                m.as_object_mut().unwrap().remove("outputs");
            }),
        ),
        (
            "feature_std[0]",
            Box::new(|m| m["feature_std"][0] = 1e-308.into()),
        ),
        (
            "feature_mean[2]",
            Box::new(|m| m["feature_mean"][2] = 1e308.into()),
        ),
    ];
    for (field, edit) in edits {
        let (_dir, onnx) = model_copy(edit);
        let path = onnx.to_str().unwrap();
        let (ok, stdout, stderr) = adaptigrip(&["check-model", "--model", path]);
        assert!(
            !ok && stderr.contains(field) && stderr.contains("lstm.json"),
            "check-model with a bad {field}: {stdout}{stderr}"
        );
        assert!(!stdout.contains("agrees"), "{stdout}");
        let combo = format!("lstm:{path}+pi");
        let (ok, _, stderr) = adaptigrip(&[
            "simulate",
            "--object",
            "linear_1",
            "--combo",
            &combo,
            "--duration",
            "1",
        ]);
        assert!(
            !ok && stderr.contains(field),
            "{combo}, bad {field}: {stderr}"
        );
    }
    // The unedited copy passes.
    let (_dir, onnx) = model_copy(|_| {});
    let (ok, stdout, stderr) = adaptigrip(&["check-model", "--model", onnx.to_str().unwrap()]);
    assert!(ok && stdout.contains("agrees"), "{stdout}{stderr}");
}

#[test]
fn check_model_refuses_a_tolerance_that_is_not_a_relative_difference() {
    for bad in ["nan", "inf", "-1e-4", "2", "abc"] {
        let flag = format!("--tolerance={bad}");
        let (ok, _, stderr) = adaptigrip(&["check-model", "--model", "models/lstm.onnx", &flag]);
        assert!(!ok && stderr.contains("--tolerance"), "{bad}: {stderr}");
    }
}

#[test]
fn gen_data_refuses_to_overwrite_an_empty_or_absurd_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    let out_s = out.to_str().unwrap();
    let gen = |extra: &[&str]| {
        let mut args = vec!["gen-data", "--train", "2", "--val", "1", "--out", out_s];
        args.extend_from_slice(extra);
        adaptigrip(&args)
    };
    let (ok, _, stderr) = gen(&[]);
    assert!(ok, "{stderr}");
    let before = std::fs::read(out.join("val_force_n.npy")).unwrap();
    // Neither an empty dataset nor another seed replaces it without --force.
    for extra in [
        &["--train", "0", "--val", "0"][..],
        &["--train", "0", "--val", "0", "--force"][..],
        &["--seed", "9"][..],
    ] {
        let (ok, _, stderr) = gen(extra);
        assert!(!ok, "{extra:?} replaced the dataset");
        assert!(
            stderr.contains("--train") || stderr.contains("--force"),
            "{extra:?}: {stderr}"
        );
        assert_eq!(std::fs::read(out.join("val_force_n.npy")).unwrap(), before);
    }
    for (flag, value) in [
        ("--noise-n", "1e308"),
        ("--noise-n", "nan"),
        ("--noise-n-max", "1e308"),
        ("--noise-free-fraction", "1.5"),
        ("--closed-loop-fraction", "nan"),
        ("--physical-fraction", "2"),
        ("--loop-estimator", "bogus"),
        ("--contact-step-fraction", "1.5"),
        ("--val", "0"),
    ] {
        let (ok, _, stderr) = gen(&[flag, value, "--force"]);
        assert!(!ok && stderr.contains(flag), "{flag} {value}: {stderr}");
        assert_eq!(std::fs::read(out.join("val_force_n.npy")).unwrap(), before);
    }
    let (ok, _, stderr) = gen(&["--seed", "9", "--force"]);
    assert!(ok, "{stderr}");
    assert_ne!(std::fs::read(out.join("val_force_n.npy")).unwrap(), before);
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(left.len(), 1, "something was left beside the dataset");
}

/// `--loop-estimator`: the shipped network drives the closed-loop sequences, which then
/// differ from those driven by the LSM or the scaled truth, and the manifest names it.
#[test]
fn gen_data_with_a_loop_estimator_records_it_in_the_manifest() {
    let dir = tempfile::tempdir().unwrap();
    let gen = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec![
            "gen-data",
            "--train",
            "3",
            "--val",
            "2",
            "--closed-loop-fraction",
            "1",
            "--out",
            out.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let (ok, _, stderr) = adaptigrip(&args);
        assert!(ok, "{extra:?}: {stderr}");
        out
    };
    let driven = gen(
        "driven",
        &[
            "--loop-estimator",
            "lstm:models/lstm.onnx",
            "--loop-estimator-fraction",
            "1",
        ],
    );
    let plain = gen("plain", &[]);
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(driven.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["loop_estimator"], "lstm:models/lstm.onnx");
    assert_eq!(manifest["loop_estimator_fraction"], 1.0);
    let plain_manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(plain.join("manifest.json")).unwrap()).unwrap();
    assert!(plain_manifest["loop_estimator"].is_null());
    let read = |d: &std::path::Path| std::fs::read(d.join("train_force_n.npy")).unwrap();
    assert_ne!(read(&driven), read(&plain));
}

#[test]
fn eval_estimators_refuses_bad_data_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    let (ok, _, stderr) = adaptigrip(&[
        "gen-data",
        "--train",
        "1",
        "--val",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    let eval = || {
        adaptigrip(&[
            "eval-estimators",
            "--data",
            out.to_str().unwrap(),
            "--estimators",
            "lsm",
            "--json",
        ])
    };
    let (ok, _, stderr) = eval();
    assert!(ok, "{stderr}");
    // A NaN force in the second sequence, step 5 (the data follow numpy's header).
    let path = out.join("val_force_n.npy");
    let good = std::fs::read(&path).unwrap();
    let mut bad = good.clone();
    let at = good.len() - 4 * 2 * 2000 + 4 * (2000 + 5);
    bad[at..at + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    std::fs::write(&path, &bad).unwrap();
    let (ok, _, stderr) = eval();
    assert!(
        !ok && stderr.contains("val_force_n.npy") && stderr.contains("sequence 1, step 5"),
        "{stderr}"
    );
    std::fs::write(&path, &good).unwrap();
    let manifest = out.join("manifest.json");
    let text = std::fs::read_to_string(&manifest).unwrap();
    let mut m: serde_json::Value = serde_json::from_str(&text).unwrap();
    m["period_s"] = serde_json::json!(0.0);
    std::fs::write(&manifest, m.to_string()).unwrap();
    let (ok, _, stderr) = eval();
    assert!(!ok && stderr.contains("period_s"), "{stderr}");
}

#[test]
fn replay_names_the_file_line_of_a_bad_truth_cell() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("log.csv");
    let mut text = String::from("time_s,force_n,position_mm,true_stiffness_n_per_mm\n");
    for i in 0..18 {
        text.push_str(&format!(
            "{},{},{},1.5\n",
            i as f64 * 0.01,
            0.1 * i as f64,
            0.01 * i as f64
        ));
        if i == 5 || i == 9 {
            text.push('\n');
        }
    }
    // File line 22 (header, 18 rows, 2 blank lines before it).
    text.push_str("0.18,1.8,0.18,NaN\n");
    std::fs::write(&log, text).unwrap();
    let (ok, _, stderr) = adaptigrip(&[
        "replay",
        "--log",
        log.to_str().unwrap(),
        "--estimators",
        "lsm",
    ]);
    assert!(
        !ok && stderr.contains("line 22 column `true_stiffness_n_per_mm`"),
        "{stderr}"
    );
}

/// The README's download needs no `--combo` (it reads whatever run the device holds): it
/// gets as far as opening the port, where a start without the image's name is refused by
/// the argument parser.
#[test]
fn a_download_needs_no_combo() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run1");
    let out = out.to_str().unwrap();
    let (ok, _, stderr) = adaptigrip(&[
        "run",
        "--port",
        "/nonexistent/tty",
        "--mode",
        "onboard",
        "--download",
        "--out",
        out,
    ]);
    assert!(!ok);
    assert!(!stderr.contains("--combo"), "{stderr}");
    assert!(
        stderr.contains("/nonexistent/tty"),
        "it did not try the port: {stderr}"
    );
    let (ok, _, stderr) = adaptigrip(&["run", "--port", "/nonexistent/tty", "--mode", "onboard"]);
    assert!(!ok && stderr.contains("--combo"), "{stderr}");
}

/// `run` bounds its work before it touches a gripper: a duration beyond an hour, a
/// non-finite one or one of fewer than 10 control periods, a NaN force limit, a plan whose
/// target the force limit would hold it below (the default trapezoid's 6 N under 2 N), a
/// corruption rate outside [0, 1] or a zero link timeout are refused with the valid range,
/// in every mode, and no QEMU is booted or port opened for them.
#[test]
fn run_refuses_unbounded_or_meaningless_settings_before_connecting() {
    let base = ["run", "--port", "/nonexistent/tty", "--combo", "lsm+pi"];
    for (extra, needle) in [
        (
            &["--duration", "1e9"][..],
            "--duration must be in (0, 3600] s",
        ),
        (
            &["--duration", "nan"][..],
            "--duration must be in (0, 3600] s",
        ),
        (&["--max-force", "nan"][..], "--max-force must be"),
        (
            &["--duration", "0.001"][..],
            "--duration = 0.001 s at a period of 0.01 s is 0 control periods: a run needs at least 10",
        ),
        (
            &["--duration", "0.01", "--mode", "onboard"][..],
            "is 1 control periods: a run needs at least 10",
        ),
        (
            &["--max-force", "2", "--mode", "onboard"][..],
            "the plan's highest target, 6 N, is not below the force limit (--max-force = 2 N)",
        ),
        (
            &["--max-force", "6", "--mode", "split"][..],
            "is not below the force limit (--max-force = 6 N)",
        ),
        (&["--fault-corrupt", "2"][..], "[0, 1]"),
        (
            &["--link-timeout-ms", "0"][..],
            "--link-timeout-ms must be in [10, 60000], got 0",
        ),
    ] {
        let args: Vec<&str> = base.iter().chain(extra).copied().collect();
        let (ok, _, stderr) = adaptigrip(&args);
        assert!(!ok, "{args:?} accepted");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(
            !stderr.contains("/nonexistent/tty"),
            "{args:?} opened the port: {stderr}"
        );
    }
}

/// A combination designed for the rig's lag is not run on a gripper whose rig is not given
/// (it would be designed for no lag), and one the device does not carry is not sent to it:
/// both refused, saying what to do, before any port is opened.
#[test]
fn run_refuses_a_lag_design_without_the_rig_and_parts_the_device_lacks() {
    for (args, needle) in [
        (
            &["--combo", "lstm@lag+pi:lag", "--mode", "host"][..],
            "lstm@lag+pi:lag is designed for the rig's lag, and the rig is not given: pass --conditions PRESET or --scenario FILE",
        ),
        (
            &["--combo", "kalman+mpc:lag", "--mode", "onboard"][..],
            "is designed for the rig's lag",
        ),
        (
            &["--combo", "kalman+mifren", "--mode", "onboard"][..],
            "kalman+mifren cannot run on the device in onboard mode: the device runs the stiffness-scaled PI (pi, pi:h2, pi:lag, pi:P:I) and the MPC (mpc, mpc:lag); MiFREN runs in host mode",
        ),
        (
            &["--combo", "oracle:1+pi", "--mode", "onboard"][..],
            "needs the object's true stiffness",
        ),
    ] {
        let args: Vec<&str> = ["run", "--port", "/nonexistent/tty"]
            .iter()
            .chain(args)
            .copied()
            .collect();
        let (ok, _, stderr) = adaptigrip(&args);
        assert!(!ok, "{args:?} accepted");
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
        assert!(!stderr.contains("/nonexistent/tty"), "{args:?}: {stderr}");
    }
}

/// A reader that closes the pipe early (`adaptigrip objects | head -1`) ends the command
/// quietly: exit status 0 and no panic message, for text and JSON output alike.
#[test]
fn a_closed_stdout_pipe_ends_the_command_without_a_panic() {
    for args in [&["objects"][..], &["stability", "--json"][..]] {
        let (reader, writer) = std::io::pipe().expect("pipe");
        // No reader from the start: the first write gets EPIPE.
        drop(reader);
        let out = Command::new(env!("CARGO_BIN_EXE_adaptigrip"))
            .args(args)
            .stdout(writer)
            .output()
            .expect("binary runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{args:?}: {:?}, {stderr}", out.status);
        assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}

/// No JSON the command line prints holds `null`: an absent value is an absent key, and an
/// unbounded interval end is the string "inf".
#[test]
fn no_json_output_holds_null() {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("no_truth.csv");
    let mut text = String::from("time_s,force_n,position_mm\n");
    for i in 0..300 {
        let t = i as f64 * 0.01;
        text += &format!("{t},{},{}\n", 0.5 + t, 2.0 + 0.5 * t);
    }
    std::fs::write(&trace, text).unwrap();
    let data = dir.path().join("data");
    let (ok, _, stderr) = adaptigrip(&[
        "gen-data",
        "--train",
        "2",
        "--val",
        "2",
        "--seed",
        "5",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    for args in [
        vec![
            "replay",
            "--log",
            trace.to_str().unwrap(),
            "--estimators",
            "lsm,kalman",
            "--json",
        ],
        vec!["stability", "--json", "--delay-steps", "1"],
        vec!["stability", "--json", "--delay-steps", "2"],
        vec!["stability", "--json", "--gains", "h2"],
        vec![
            "eval-estimators",
            "--data",
            data.to_str().unwrap(),
            "--estimators",
            "lsm",
            "--json",
        ],
    ] {
        let (ok, stdout, stderr) = adaptigrip(&args);
        assert!(ok, "{args:?}: {stderr}");
        assert!(!stdout.contains("null"), "{args:?}: {stdout}");
        serde_json::from_str::<serde_json::Value>(&stdout).unwrap();
    }
}

/// A negative value of any numeric flag is refused naming the flag and its range, not with
/// clap's "unexpected argument '-1' found".
#[test]
fn negative_values_are_refused_naming_the_flag() {
    for args in [
        &[
            "simulate",
            "--object",
            "tofu",
            "--combo",
            "lsm+pi",
            "--duration",
            "-1",
        ][..],
        &[
            "simulate", "--object", "tofu", "--combo", "lsm+pi", "--seed", "-1",
        ],
        &["bench", "--seeds", "-1"],
        &["bench", "--duration", "-1"],
        &["grasp", "--duration", "-1"],
        &["grasp", "--seed", "-1"],
        &["grasp", "--lift-acceleration", "-1"],
        &["run", "--emulated", "--combo", "lsm+pi", "--duration", "-1"],
        &[
            "run",
            "--emulated",
            "--combo",
            "lsm+pi",
            "--max-force",
            "-1",
        ],
        &[
            "run",
            "--emulated",
            "--combo",
            "lsm+pi",
            "--watchdog-ms",
            "-1",
        ],
        &[
            "run",
            "--emulated",
            "--combo",
            "lsm+pi",
            "--fault-corrupt",
            "-1",
        ],
        &[
            "run",
            "--emulated",
            "--combo",
            "lsm+pi",
            "--fault-host-silence-at",
            "-1",
        ],
        &[
            "run",
            "--emulated",
            "--combo",
            "lsm+pi",
            "--link-timeout-ms",
            "-1",
        ],
        &[
            "run",
            "--emulated",
            "--combo",
            "lsm+pi",
            "--max-telemetry-loss",
            "-1",
        ],
        &["eval-estimators", "--count", "-1"],
        &["eval-estimators", "--noise-n", "-1"],
        &["gen-data", "--train", "-1", "--out", "/nonexistent/x"],
        &["gen-data", "--noise-n", "-1", "--out", "/nonexistent/x"],
        &["check-model", "--tolerance", "-1"],
        &["stability", "--delay-steps", "-1"],
    ] {
        let (ok, _, stderr) = adaptigrip(args);
        assert!(!ok, "{args:?} accepted");
        assert!(
            !stderr.contains("unexpected argument"),
            "{args:?}: {stderr}"
        );
        let flag = args[args.iter().position(|a| *a == "-1").unwrap() - 1];
        assert!(stderr.contains(flag), "{args:?}: {stderr}");
        assert!(stderr.contains("-1"), "{args:?}: {stderr}");
    }
}

/// Errors that name the flag: a count of 0, an empty list of names, a watchdog beyond the
/// device's range, a firmware file that is not an image.
#[test]
fn errors_name_the_flag_and_the_valid_range() {
    let dir = tempfile::tempdir().unwrap();
    let not_elf = dir.path().join("firmware.bin");
    std::fs::write(&not_elf, b"not an image at all, longer than a header").unwrap();
    for (args, needles) in [
        (
            &["eval-estimators", "--count", "0"][..],
            &["--count", "[1,"][..],
        ),
        (&["grasp", "--names", ""], &["--names"]),
        (
            &[
                "run",
                "--emulated",
                "--combo",
                "lsm+pi",
                "--watchdog-ms",
                "65535",
            ],
            &["--watchdog-ms", "[1, 200]", "65535"],
        ),
        (
            &[
                "run",
                "--emulated",
                "--combo",
                "lsm+pi",
                "--watchdog-ms",
                "0",
            ],
            &["--watchdog-ms", "[1, 200]"],
        ),
        (
            &[
                "run",
                "--emulated",
                "--combo",
                "lsm+pi",
                "--firmware",
                not_elf.to_str().unwrap(),
            ],
            &["not a firmware image", "ELF"],
        ),
    ] {
        let (ok, _, stderr) = adaptigrip(args);
        assert!(!ok, "{args:?} accepted");
        for needle in needles {
            assert!(
                stderr.contains(needle),
                "{args:?}: no {needle:?} in {stderr}"
            );
        }
    }
}

/// `--out` and `export-native` never overwrite without `--force`.
#[test]
fn outputs_are_not_overwritten_without_force() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let out_s = out.to_str().unwrap();
    let sim = |extra: &[&str]| {
        let mut args = vec![
            "simulate",
            "--object",
            "tofu",
            "--combo",
            "lsm+pi",
            "--duration",
            "2",
            "--out",
            out_s,
        ];
        args.extend_from_slice(extra);
        adaptigrip(&args)
    };
    let (ok, _, stderr) = sim(&[]);
    assert!(ok, "{stderr}");
    let trace = std::fs::read(out.join("trace.csv")).unwrap();
    std::fs::write(out.join("trace.csv"), b"mine").unwrap();
    let (ok, _, stderr) = sim(&[]);
    assert!(!ok, "overwrote {out_s}");
    assert!(
        stderr.contains("--force") && stderr.contains(out_s),
        "{stderr}"
    );
    assert_eq!(std::fs::read(out.join("trace.csv")).unwrap(), b"mine");
    let (ok, _, stderr) = sim(&["--force"]);
    assert!(ok, "{stderr}");
    assert_eq!(std::fs::read(out.join("trace.csv")).unwrap(), trace);

    let blob = dir.path().join("m.bin");
    std::fs::write(&blob, b"mine").unwrap();
    let export = |extra: &[&str]| {
        let mut args = vec![
            "export-native",
            "--model",
            "models/lstm.onnx",
            "--out",
            blob.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        adaptigrip(&args)
    };
    let (ok, _, stderr) = export(&[]);
    assert!(!ok && stderr.contains("--force"), "{stderr}");
    assert_eq!(std::fs::read(&blob).unwrap(), b"mine");
    let (ok, _, stderr) = export(&["--force"]);
    assert!(ok, "{stderr}");
    assert_eq!(
        std::fs::read(&blob).unwrap(),
        std::fs::read("models/lstm.bin").unwrap()
    );
}

/// A gen-data that was killed (SIGINT skips its clean-up) leaves a hidden partial directory;
/// the next run removes it and says so. One of a live process is left alone.
#[test]
fn the_next_gen_data_removes_what_an_interrupted_one_left() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("data");
    // A process id no live process has (beyond Linux's pid_max).
    let stale = dir.path().join(".data.partial-4194305-1-0");
    let live = dir
        .path()
        .join(format!(".data.partial-{}-1-0", std::process::id()));
    for d in [&stale, &live] {
        std::fs::create_dir(d).unwrap();
        std::fs::write(d.join("train_force_n.npy"), vec![0u8; 1024]).unwrap();
    }
    let (ok, _, stderr) = adaptigrip(&[
        "gen-data",
        "--train",
        "1",
        "--val",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{stderr}");
    assert!(
        !stale.exists(),
        "the stale partial directory is still there"
    );
    assert!(
        stderr.contains("interrupted gen-data") && stderr.contains(".data.partial-4194305"),
        "{stderr}"
    );
    assert!(live.exists(), "a live run's directory was removed");
}

/// A trace's error is located by its file line in a long file too (found in an index of the
/// newlines made once, not by recounting them from the start for every record).
#[test]
fn replay_names_the_line_of_a_bad_cell_in_a_long_trace() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("long.csv");
    let mut text = String::from("time_s,force_n,position_mm\n");
    for i in 0..60_000 {
        let t = i as f64 * 0.01;
        text += &format!(
            "{t},{},{}\n",
            1.0 + (t * 0.1).sin(),
            2.0 + 0.1 * (t * 0.1).sin()
        );
    }
    text += "600.0,oops,2.0\n";
    std::fs::write(&path, text).unwrap();
    let (ok, _, stderr) = adaptigrip(&[
        "replay",
        "--log",
        path.to_str().unwrap(),
        "--estimators",
        "lsm",
    ]);
    assert!(!ok);
    assert!(
        stderr.contains("line 60002") && stderr.contains("force_n"),
        "{stderr}"
    );
}
