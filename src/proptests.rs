//! Property tests (proptest) of the parser, the random fields and the integrator, through
//! their public API only: no input makes them panic, and without co-leader terms the
//! integrator moves the centre of mass uniformly (the link forces are internal).

use crate::model::dynamics::{Model, Residual};
use crate::model::integrator::Integrator;
use crate::presets::{self, FieldSpec, FormationSpec};
use crate::scenario::value::Value;
use crate::scenario::{Gains, Scenario};
use proptest::prelude::*;

fn leaf() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        any::<i64>().prop_map(Value::Int),
        (-5i64..10).prop_map(Value::Int),
        any::<f64>().prop_map(Value::Float),
        prop::sample::select(vec![
            0.0,
            -0.0,
            1e-308,
            5e-324,
            1e6,
            1e154,
            1e308,
            -1e308,
            f64::NAN,
            f64::INFINITY
        ])
        .prop_map(Value::Float),
        (-20.0f64..20.0).prop_map(Value::Float),
        "[a-z_]{0,8}".prop_map(Value::Str),
        prop::sample::select(vec!["hull", "coleaders", "all", "none", "medium", "gap"])
            .prop_map(|s| Value::Str(s.to_string())),
    ]
}

/// Any value tree, up to 4 levels deep.
fn value() -> impl Strategy<Value = Value> {
    leaf().prop_recursive(4, 48, 6, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(Value::List),
            prop::collection::vec(("[a-z_]{1,10}", inner), 0..5).prop_map(Value::Map),
        ]
    })
}

fn map(items: Vec<(&str, Value)>) -> Value {
    Value::Map(items.into_iter().map(|(k, v)| (k.to_string(), v)).collect())
}

fn pair(x: f64, y: f64) -> Value {
    Value::List(vec![Value::Float(x), Value::Float(y)])
}

/// Trees with the scenario's keys, each holding either a sensible value or any value.
fn scenario_like() -> impl Strategy<Value = Value> {
    let shape = prop::collection::vec((-10.0f64..10.0, -10.0f64..10.0), 0..7)
        .prop_map(|p| Value::List(p.into_iter().map(|(x, y)| pair(x, y)).collect()));
    let either = |good: BoxedStrategy<Value>| prop_oneof![3 => good, 1 => value()];
    (
        either(shape.boxed()),
        either((0.1f64..5.0).prop_map(Value::Float).boxed()),
        either(
            ((-30.0f64..-20.0), (-5.0f64..5.0))
                .prop_map(|(x, y)| pair(x, y))
                .boxed(),
        ),
        either((0.1f64..3.0).prop_map(Value::Float).boxed()),
        either((0.1f64..2.0).prop_map(Value::Float).boxed()),
        either((0.01f64..0.2).prop_map(Value::Float).boxed()),
        value(),
    )
        .prop_map(|(shape, mass, center, radius, duration, dt, extra)| {
            map(vec![
                ("formation", map(vec![("shape", shape), ("mass", mass)])),
                ("start", map(vec![("center", center)])),
                (
                    "obstacles",
                    Value::List(vec![map(vec![
                        ("center", pair(0.0, 30.0)),
                        ("radius", radius),
                    ])]),
                ),
                (
                    "sim",
                    map(vec![
                        ("duration", duration),
                        ("dt", dt.clone()),
                        ("max_substep", dt),
                    ]),
                ),
                ("controller", extra),
            ])
        })
}

/// A valid scenario: distinct points, masses, velocities and gains within their bounds.
fn valid_scenario(tiny_gains: bool) -> impl Strategy<Value = Scenario> {
    (
        prop::collection::btree_set((-6i32..6, -6i32..6), 2..8),
        prop::collection::vec(0.2f64..5.0, 8),
        prop::collection::vec((-3.0f64..3.0, -3.0f64..3.0), 8),
        10.0f64..1e4,
        10.0f64..1e4,
        0.1f64..10.0,
        0.0f64..30.0,
    )
        .prop_map(move |(pts, masses, vel, k, c, gain, nu)| {
            let n = pts.len();
            let shape: Vec<Value> = pts
                .iter()
                .map(|&(x, y)| pair(x as f64 * 0.7, y as f64 * 0.9))
                .collect();
            let controller = if tiny_gains {
                map(vec![
                    ("alpha", Value::Float(1e-12)),
                    ("b", Value::Float(1e-12)),
                    ("avoid", Value::Str("none".into())),
                ])
            } else {
                map(vec![
                    ("alpha", Value::Float(gain)),
                    ("b", Value::Float(gain)),
                    ("nu_gain", Value::Float(nu)),
                ])
            };
            let v = map(vec![
                (
                    "formation",
                    map(vec![
                        ("shape", Value::List(shape)),
                        (
                            "mass",
                            Value::List(masses[..n].iter().map(|&m| Value::Float(m)).collect()),
                        ),
                        ("stiffness", Value::Float(k)),
                        ("damping", Value::Float(c)),
                    ]),
                ),
                (
                    "start",
                    map(vec![
                        ("center", pair(-15.0, 1.0)),
                        (
                            "velocities",
                            Value::List(vel[..n].iter().map(|&(x, y)| pair(x, y)).collect()),
                        ),
                    ]),
                ),
                ("controller", controller),
                (
                    "obstacles",
                    Value::List(if tiny_gains {
                        vec![]
                    } else {
                        vec![map(vec![
                            ("center", pair(-7.0, 1.5)),
                            ("radius", Value::Float(1.0)),
                        ])]
                    }),
                ),
            ]);
            Scenario::from_value(&v).expect("the strategy builds valid scenarios")
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn parser_never_panics_on_text(text in ".{0,200}") {
        let _ = Scenario::from_toml_str(&text);
        let _ = Scenario::from_json_str(&text);
    }

    #[test]
    fn parser_never_panics_on_value_trees(v in value()) {
        let _ = Scenario::from_value(&v);
        let _ = FieldSpec::from_value(&v);
        let _ = FormationSpec::from_value(&v, None);
        let _ = Gains::from_value(&v, "controller", Gains::default());
    }

    #[test]
    fn accepted_scenarios_round_trip_within_bounds(v in scenario_like()) {
        if let Ok(s) = Scenario::from_value(&v) {
            prop_assert_eq!(Scenario::from_value(&s.to_value()).unwrap(), s.clone());
            prop_assert_eq!(Scenario::from_json_str(&s.to_value().to_json_string()).unwrap(), s.clone());
            for p in s.shape.iter().chain(s.start_positions().iter()) {
                prop_assert!(p[0].abs() <= crate::scenario::limits::MAX_COORD);
                prop_assert!(p[1].abs() <= crate::scenario::limits::MAX_COORD);
            }
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn random_fields_never_panic(
        seed in any::<u64>(),
        formation in value(),
        field_v in value(),
        n in prop::option::of(0usize..40),
    ) {
        let f = FormationSpec::from_value(&formation, n)
            .unwrap_or_else(|_| FormationSpec::preset("pentagon"));
        if let Ok(fd) = FieldSpec::from_value(&field_v) {
            let _ = presets::random_scenario(seed, &f, &fd, Gains::default());
        }
    }

    #[test]
    fn integrator_never_panics(
        s in valid_scenario(false),
        dnu in prop::collection::vec(-1e3f64..1e3, 8),
        acc in prop::collection::vec(-1e3f64..1e3, 16),
        dt in 0.001f64..0.2,
    ) {
        let model = Model::new(&s);
        let mut state = Model::initial_state(&s);
        let n = model.n;
        let mut res = Residual::zeros(n);
        res.dnu.copy_from_slice(&dnu[..n]);
        res.accel[0].copy_from_slice(&acc[..n]);
        res.accel[1].copy_from_slice(&acc[8..8 + n]);
        let mut integ = Integrator::new(n);
        for _ in 0..5 {
            if integ.step(&model, &mut state, &res, dt).is_err() {
                break; // a clear error is allowed; a panic or a silent NaN is not
            }
            prop_assert!(state.is_finite());
        }
    }

    #[test]
    fn centre_of_mass_moves_uniformly_without_coleader_terms(s in valid_scenario(true)) {
        // α = b = 1e-12 and no avoidance: only the link forces act, and they are internal,
        // so the momentum is kept and the centre of mass moves in a straight line.
        let model = Model::new(&s);
        let mut state = Model::initial_state(&s);
        let n = model.n;
        let mass: f64 = model.mass.iter().sum();
        let centre = |st: &crate::model::dynamics::State, a: usize| {
            (0..n).map(|i| model.mass[i] * st.x[a][i]).sum::<f64>() / mass
        };
        let momentum = |st: &crate::model::dynamics::State, a: usize| {
            (0..n).map(|i| model.mass[i] * st.v[a][i]).sum::<f64>()
        };
        let c0 = [centre(&state, 0), centre(&state, 1)];
        let p0 = [momentum(&state, 0), momentum(&state, 1)];
        let res = Residual::zeros(n);
        let mut integ = Integrator::new(n);
        let dt = 0.05;
        let steps = 20;
        for _ in 0..steps {
            integ.step(&model, &mut state, &res, dt).unwrap();
        }
        let t = dt * steps as f64;
        for a in 0..2 {
            let want = c0[a] + p0[a] / mass * t;
            prop_assert!((centre(&state, a) - want).abs() < 1e-6, "axis {a}: {} vs {want}", centre(&state, a));
            prop_assert!((momentum(&state, a) - p0[a]).abs() < 1e-6 * (1.0 + p0[a].abs()));
        }
    }
}

/// Shapes of 2 … 600 agents at every scale and spacing (1e-9 m … 1e4 m), anywhere within
/// the coordinates' bound: lattices, lines and clusters.
fn shape_at_any_scale() -> impl Strategy<Value = (Vec<[f64; 2]>, f64)> {
    (
        2usize..600,
        0u8..3,
        -8.9f64..4.0,
        -1.0f64..1.0,
        -1.0f64..1.0,
        any::<u64>(),
        prop::sample::select(vec![0.0, 1e-6, 0.1, 1.0]),
    )
        .prop_map(|(n, kind, log_spacing, ox, oy, seed, cd)| {
            let s = 10f64.powf(log_spacing);
            let w = (n as f64).sqrt().ceil() as usize;
            let mut h = seed | 1;
            let mut unit = || {
                // xorshift: a cheap, seeded cluster
                h ^= h << 13;
                h ^= h >> 7;
                h ^= h << 17;
                (h >> 11) as f64 / (1u64 << 53) as f64
            };
            let pts: Vec<[f64; 2]> = (0..n)
                .map(|i| match kind {
                    0 => [(i % w) as f64 * s, (i / w) as f64 * s],
                    1 => [i as f64 * s, 0.0],
                    _ => [unit() * s * w as f64, unit() * s * w as f64],
                })
                .collect();
            let extent = pts
                .iter()
                .flat_map(|p| p.iter())
                .fold(0.0f64, |a, &x| a.max(x.abs()));
            let room = (1e6 - extent).max(0.0) * 0.5;
            let pts = pts
                .into_iter()
                .map(|p| [p[0] + ox * room, p[1] + oy * room])
                .collect();
            (pts, cd)
        })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// A shape at any scale and spacing is refused naming the shape (points closer than
    /// 1e-9 m, or packed within the contact distance) or simulates one control step to a
    /// finite state (or a clear error) in bounded time; never a panic.
    #[test]
    fn shapes_at_every_scale_validate_or_simulate(case in shape_at_any_scale()) {
        let (shape, cd) = case;
        let v = map(vec![
            (
                "formation",
                map(vec![(
                    "shape",
                    Value::List(shape.iter().map(|p| pair(p[0], p[1])).collect()),
                )]),
            ),
            (
                "sim",
                map(vec![
                    ("duration", Value::Float(0.1)),
                    ("contact_distance", Value::Float(cd)),
                ]),
            ),
        ]);
        let t = std::time::Instant::now();
        match Scenario::from_value(&v) {
            Err(e) => prop_assert!(e.to_string().starts_with("formation.shape"), "{e}"),
            Ok(s) => {
                if let Ok(r) = crate::model::sim::simulate(&s, None, None) {
                    prop_assert!(r.positions.iter().all(|x| x.is_finite()));
                }
            }
        }
        prop_assert!(t.elapsed().as_secs_f64() < 30.0, "{} agents: {:?}", shape.len(), t.elapsed());
    }
}
