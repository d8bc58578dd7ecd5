//! The server against a Rust client (tonic) over loopback: episodes equal the in-process
//! environment's bit for bit, refusals leave the world unchanged, and limits hold.

use super::proto::environment_client::EnvironmentClient;
use super::proto::environment_request::Payload as Req;
use super::proto::environment_response::Payload as Resp;
use super::proto::{
    CreateWorldRequest, EnvironmentRequest, EnvironmentResponse, JoinWorldRequest, ResetRequest,
    StepRequest, Tensor,
};
use super::tensor::{f32_tensor, i64_tensor, str_tensor, u64_tensor};
use super::world::{OBSERVATIONS, code};
use super::{ServeConfig, Server};
use crate::env::{Env, EnvConfig};
use crate::scenario::value::Value;
use std::collections::HashMap;
use std::sync::Arc;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;

fn uid(name: &str) -> u64 {
    OBSERVATIONS.iter().position(|&n| n == name).unwrap() as u64 + 1
}

struct Stream {
    tx: mpsc::Sender<EnvironmentRequest>,
    rx: tonic::Streaming<EnvironmentResponse>,
}

impl Stream {
    async fn open(addr: std::net::SocketAddr) -> Stream {
        let mut client = EnvironmentClient::connect(format!("http://{addr}"))
            .await
            .expect("connect");
        let (tx, rx) = mpsc::channel(4);
        let rx = client
            .process(ReceiverStream::new(rx))
            .await
            .expect("stream")
            .into_inner();
        Stream { tx, rx }
    }

    async fn send(&mut self, p: Req) -> Resp {
        self.tx
            .send(EnvironmentRequest { payload: Some(p) })
            .await
            .unwrap();
        self.rx.message().await.unwrap().unwrap().payload.unwrap()
    }
}

fn settings(pairs: &[(&str, Tensor)]) -> HashMap<String, Tensor> {
    pairs
        .iter()
        .map(|(k, t)| (k.to_string(), t.clone()))
        .collect()
}

fn floats(t: &Tensor) -> Vec<f32> {
    match &t.payload {
        Some(super::proto::tensor::Payload::Floats(a)) => a.array.clone(),
        p => panic!("not floats: {p:?}"),
    }
}

fn doubles(t: &Tensor) -> Vec<f64> {
    match &t.payload {
        Some(super::proto::tensor::Payload::Doubles(a)) => a.array.clone(),
        p => panic!("not doubles: {p:?}"),
    }
}

fn runtime() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap()
}

fn server() -> Server {
    Server::start(ServeConfig {
        port: 0,
        max_worlds: 4,
        ..ServeConfig::default()
    })
    .unwrap()
}

#[test]
fn an_episode_over_the_wire_is_the_local_episode() {
    let server = server();
    let addr = server.address();
    let rt = runtime();
    rt.block_on(async {
        let mut s = Stream::open(addr).await;
        let Resp::CreateWorld(c) = s
            .send(Req::CreateWorld(CreateWorldRequest {
                settings: settings(&[
                    ("field", str_tensor(vec!["medium".into()], &[])),
                    ("max_episode_steps", i64_tensor(vec![40], &[])),
                ]),
            }))
            .await
        else {
            panic!("create")
        };
        let Resp::JoinWorld(_) = s
            .send(Req::JoinWorld(JoinWorldRequest {
                world_name: c.world_name.clone(),
                settings: HashMap::new(),
            }))
            .await
        else {
            panic!("join")
        };
        s.send(Req::Reset(ResetRequest {
            settings: settings(&[("seed", u64_tensor(vec![11], &[]))]),
        }))
        .await;
        let cfg = EnvConfig::from_value(
            &Value::Map(vec![("field".into(), Value::Str("medium".into()))]),
            None,
        )
        .unwrap();
        let mut local = Env::new(Arc::new(cfg)).unwrap();
        local.reset(Some(11)).unwrap();
        let od = local.config().obs_dim();
        let ad = local.config().act_dim();
        let mut want = vec![0.0f32; od];
        let req = |a: Vec<f32>| {
            Req::Step(StepRequest {
                actions: HashMap::from([(1, f32_tensor(a, &[ad]))]),
                requested_observations: vec![uid("observation"), uid("reward")],
            })
        };
        // the first step of a sequence returns the first observation, its action ignored
        let Resp::Step(first) = s.send(req(vec![0.5; ad])).await else {
            panic!("first step")
        };
        local.observe(&mut want);
        assert_eq!(floats(&first.observations[&uid("observation")]), want);
        for k in 0..40 {
            let a: Vec<f32> = (0..ad)
                .map(|j| ((k * 7 + j) % 5) as f32 * 0.4 - 0.8)
                .collect();
            let Resp::Step(r) = s.send(req(a.clone())).await else {
                panic!("step")
            };
            let out = local.step(&a).unwrap();
            local.observe(&mut want);
            assert_eq!(
                floats(&r.observations[&uid("observation")]),
                want,
                "step {k}"
            );
            assert_eq!(doubles(&r.observations[&uid("reward")]), vec![out.reward]);
            let expect = if out.terminated {
                2
            } else if k == 39 {
                3 // INTERRUPTED: the time limit
            } else {
                1
            };
            assert_eq!(r.state, expect, "state at step {k}");
            if out.terminated {
                break;
            }
        }
    });
}

#[test]
fn a_refused_step_changes_nothing_and_names_the_field() {
    let server = server();
    let addr = server.address();
    runtime().block_on(async {
        let mut s = Stream::open(addr).await;
        // a step before joining
        let Resp::Error(e) = s
            .send(Req::Step(StepRequest {
                actions: HashMap::new(),
                requested_observations: vec![],
            }))
            .await
        else {
            panic!("a step before join is refused")
        };
        assert_eq!(e.code, code::FAILED_PRECONDITION);
        // an unknown setting, and a bad value, named
        let Resp::Error(e) = s
            .send(Req::CreateWorld(CreateWorldRequest {
                settings: settings(&[("fieldd", str_tensor(vec!["x".into()], &[]))]),
            }))
            .await
        else {
            panic!("unknown setting")
        };
        assert_eq!(e.code, code::INVALID_ARGUMENT);
        assert!(e.message.contains("'fieldd'"), "{}", e.message);
        let Resp::Error(e) = s
            .send(Req::CreateWorld(CreateWorldRequest {
                settings: settings(&[("dt", f32_tensor(vec![-1.0], &[]))]),
            }))
            .await
        else {
            panic!("bad dt")
        };
        assert!(e.message.starts_with("dt:"), "{}", e.message);
        // the world limit
        for _ in 0..4 {
            let r = s
                .send(Req::CreateWorld(CreateWorldRequest {
                    settings: HashMap::new(),
                }))
                .await;
            assert!(matches!(r, Resp::CreateWorld(_)));
        }
        let Resp::Error(e) = s
            .send(Req::CreateWorld(CreateWorldRequest {
                settings: HashMap::new(),
            }))
            .await
        else {
            panic!("over the world limit")
        };
        assert_eq!(e.code, code::RESOURCE_EXHAUSTED);
    });
    // the stream closed: its worlds are freed
    for _ in 0..200 {
        if server.worlds() == 0 {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    panic!(
        "the closed stream's worlds are still alive: {}",
        server.worlds()
    );
}
