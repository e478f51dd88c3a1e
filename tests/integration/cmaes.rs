//! The CMA-ES optimiser: deterministic, resumable from JSON mid-run, strict about tells, and
//! inside its box.

use softspin_analysis::cmaes::{Cmaes, CmaesConfig, CmaesError};

fn sphere(x: &[f64]) -> f64 {
    x.iter().map(|v| v * v).sum()
}

fn tell_all(es: &mut Cmaes, f: fn(&[f64]) -> f64) {
    let cands = es.ask().unwrap();
    let told: Vec<(String, f64)> = cands.iter().map(|c| (c.id.clone(), f(&c.x))).collect();
    es.tell(&told).unwrap();
}

fn boxed(seed: u64) -> Cmaes {
    let mut c = CmaesConfig::new(vec![-12.0, 0.0, 12.0, 0.0, 0.0, 0.0, 0.25, 0.0], 0.3);
    c.popsize = Some(13);
    c.seed = seed;
    c.bounds = Some((
        vec![-20.0, -20.0, -20.0, -20.0, -20.0, -20.0, 0.0, -40.0],
        vec![20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 0.5, 40.0],
    ));
    Cmaes::new(c).unwrap()
}

fn shifted(x: &[f64]) -> f64 {
    // Optimum at the corner-ish point (19, ..., 0.45, 35): pushes candidates against the box.
    let t = [19.0, -19.0, 19.0, -19.0, 19.0, -19.0, 0.45, 35.0];
    x.iter().zip(t).map(|(a, b)| ((a - b) / 10.0).powi(2)).sum()
}

#[test]
fn same_seed_gives_the_same_generations_bit_for_bit() {
    let run = |seed| {
        let mut es = boxed(seed);
        let mut all = Vec::new();
        for _ in 0..10 {
            let cands = es.ask().unwrap();
            let told: Vec<(String, f64)> = cands
                .iter()
                .map(|c| (c.id.clone(), shifted(&c.x)))
                .collect();
            all.extend(cands.into_iter().map(|c| c.x));
            es.tell(&told).unwrap();
        }
        (all, es.to_json().unwrap())
    };
    let (a, sa) = run(3);
    let (b, sb) = run(3);
    assert!(a == b && sa == sb, "same seed, different generations");
    assert!(a != run(4).0, "a different seed should sample differently");
}

#[test]
fn state_round_trips_through_json_mid_run() {
    let mut a = boxed(9);
    for _ in 0..4 {
        tell_all(&mut a, shifted);
    }
    // Save with a generation asked but not told, as a killed campaign would.
    let pending = a.ask().unwrap();
    let mut b = Cmaes::from_json(&a.to_json().unwrap()).unwrap();
    assert_eq!(b.pending(), pending.as_slice());
    assert!(a == b);
    let told: Vec<(String, f64)> = pending
        .iter()
        .map(|c| (c.id.clone(), shifted(&c.x)))
        .collect();
    a.tell(&told).unwrap();
    b.tell(&told).unwrap();
    for _ in 0..5 {
        tell_all(&mut a, shifted);
        tell_all(&mut b, shifted);
    }
    assert_eq!(a.to_json().unwrap(), b.to_json().unwrap());
    assert_eq!(a.ask().unwrap(), b.ask().unwrap());
}

#[test]
fn unknown_missing_repeated_and_non_finite_tells_are_refused() {
    let mut es = boxed(1);
    let cands = es.ask().unwrap();
    let mut told: Vec<(String, f64)> = cands.iter().map(|c| (c.id.clone(), 1.0)).collect();
    let mut bad = told.clone();
    bad[0].0 = "g007-c99".into();
    assert_eq!(es.tell(&bad), Err(CmaesError::UnknownId("g007-c99".into())));
    let mut bad = told.clone();
    bad[1].0 = bad[0].0.clone();
    assert_eq!(
        es.tell(&bad),
        Err(CmaesError::RepeatedId(told[0].0.clone()))
    );
    assert_eq!(
        es.tell(&told[1..]),
        Err(CmaesError::MissingIds(vec![told[0].0.clone()]))
    );
    let mut bad = told.clone();
    bad[2].1 = f64::NAN;
    assert!(matches!(es.tell(&bad), Err(CmaesError::NotFinite { .. })));
    // A refused tell changes nothing: the generation can still be told.
    assert_eq!(es.ask(), Err(CmaesError::Pending(0)));
    told.reverse();
    es.tell(&told).unwrap();
    assert_eq!(es.generation(), 1);
    assert!(
        matches!(es.tell(&told), Err(CmaesError::UnknownId(_))),
        "told twice"
    );
}

#[test]
fn every_candidate_stays_inside_the_bounds() {
    let mut es = boxed(5);
    let (lo, hi) = (
        [-20.0, -20.0, -20.0, -20.0, -20.0, -20.0, 0.0, -40.0],
        [20.0, 20.0, 20.0, 20.0, 20.0, 20.0, 0.5, 40.0],
    );
    let mut at_edge = 0;
    for _ in 0..40 {
        let cands = es.ask().unwrap();
        for c in &cands {
            for i in 0..8 {
                assert!(
                    c.x[i] >= lo[i] && c.x[i] <= hi[i],
                    "{} outside: {:?}",
                    c.id,
                    c.x
                );
                if hi[i] - c.x[i] < 0.05 * (hi[i] - lo[i]) {
                    at_edge += 1;
                }
            }
        }
        let told: Vec<(String, f64)> = cands
            .iter()
            .map(|c| (c.id.clone(), shifted(&c.x)))
            .collect();
        es.tell(&told).unwrap();
    }
    assert!(
        at_edge > 100,
        "the optimum sits near the box: candidates should reach it"
    );
    let mean = es.mean();
    assert!((mean[7] - 35.0).abs() < 2.0, "mean g {}", mean[7]);
}

#[test]
fn converges_on_the_sphere() {
    let mut es = Cmaes::new(CmaesConfig::new(vec![1.0; 8], 0.5)).unwrap();
    for _ in 0..300 {
        tell_all(&mut es, sphere);
    }
    let (_, f) = es.best().unwrap();
    assert!(f < 1e-12, "best f {f}");
    assert!(es.should_stop().is_none() || es.sigma() < 1e-6);
}
