use adaptigrip_core::{Sample, StiffnessEstimator};
use adaptigrip_estimators::{Kalman, KalmanSettings, Lsm, LsmSettings};

struct Rng(u64);
impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E3779B97F4A7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58476D1CE4E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D049BB133111EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

// trapezoid 1->6 N: rise_s, hold 2, fall, hold 2
fn trapezoid(t: f64, rise: f64) -> f64 {
    let cyc = 2.0 * rise + 4.0;
    let u = t % cyc;
    if u < rise {
        1.0 + 5.0 * u / rise
    } else if u < rise + 2.0 {
        6.0
    } else if u < 2.0 * rise + 2.0 {
        6.0 - 5.0 * (u - rise - 2.0) / rise
    } else {
        1.0
    }
}

fn run(
    settings: KalmanSettings,
    k: f64,
    rise: f64,
    noise: f64,
    q: f64,
    seed: u64,
    secs: f64,
    drift: f64,
) -> (f64, f64, f64) {
    let mut e = Kalman::new(settings).unwrap();
    let mut lsm = Lsm::new(LsmSettings::default()).unwrap();
    let mut rng = Rng(seed);
    let n = (secs * 100.0) as usize;
    let mut khat = 0.0;
    let mut kl = 0.0;
    let mut errs = vec![];
    for i in 0..n {
        let t = i as f64 * 0.01;
        let f = trapezoid(t, rise);
        let x = f / k + drift * i as f64;
        let xq = if q > 0.0 { (x / q).round() * q } else { x };
        let fm = f + noise * rng.normal();
        let s = Sample::new(t, fm, xq);
        khat = e.update(&s);
        kl = lsm.update(&s);
        if t > secs / 2.0 {
            errs.push((khat / k).ln().abs());
        }
    }
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let max = errs.iter().cloned().fold(0.0, f64::max);
    let _ = kl;
    (khat / k, mean.exp(), max.exp())
}

#[test]
fn scratch() {
    let sd: f64 = std::env::var("SD")
        .map(|v| v.parse().unwrap())
        .unwrap_or(1e-3);
    let qd: f64 = std::env::var("QD")
        .map(|v| v.parse().unwrap())
        .unwrap_or(1e-6);
    for &(alpha, minf, qc) in &[
        (0.2, 0.01, 0.005),
        (0.1, 0.01, 0.005),
        (0.1, 0.01, 0.002),
        (0.1, 0.01, 0.01),
        (0.05, 0.005, 0.005),
    ] {
        let s = KalmanSettings {
            smoothing: alpha,
            min_force_change_n: minf,
            compliance_process_noise_per_period: qc,
            initial_drift_uncertainty_mm_per_period: sd,
            drift_process_noise_mm_per_period: qd,
            ..Default::default()
        };
        for &k in &[0.05, 1.0, 8.0] {
            for &rise in &[2.0, 0.5] {
                let mut line = format!("a={alpha} minf={minf} qc={qc} k={k} rise={rise}:");
                for seed in 0..3 {
                    let (fin, mean, max) = run(s, k, rise, 0.02, 0.001, seed, 40.0, 0.0);
                    line += &format!(" [{fin:.3} {mean:.3} {max:.3}]");
                }
                println!("{line}");
            }
        }
    }
}

#[test]
fn trace() {
    let k = std::env::var("K")
        .map(|v| v.parse().unwrap())
        .unwrap_or(1.0);
    let seed = std::env::var("SEED")
        .map(|v| v.parse().unwrap())
        .unwrap_or(0);
    let settings = KalmanSettings {
        smoothing: 0.1,
        min_force_change_n: 0.01,
        ..Default::default()
    };
    let mut e = Kalman::new(settings).unwrap();
    let mut rng = Rng(seed);
    let mut last = 0.0;
    for i in 0..4000 {
        let t = i as f64 * 0.01;
        let f = trapezoid(t, 2.0);
        let x = f / k;
        let xq = (x / 0.001).round() * 0.001;
        let fm = f + 0.02 * rng.normal();
        let kh = e.update(&Sample::new(t, fm, xq));
        if (kh / last).ln().abs() > 0.05 || i % 100 == 0 {
            let p = e.covariance();
            println!(
                "t={t:.2} F={f:.3} k={kh:.4} d={:.2e} sc={:.3e} sd={:.2e} r={:.3}",
                e.drift_mm_per_period(),
                p[0][0].sqrt(),
                p[1][1].sqrt(),
                p[0][1] / (p[0][0] * p[1][1]).sqrt()
            );
            last = kh;
        }
    }
}
