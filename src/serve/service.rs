//! The `Environment.Process` stream: one session per stream, a registry of worlds shared by
//! all streams, limits, authentication and a clean shutdown.
//!
//! ## Lifetimes
//! A world lives while the stream that created it is open or a stream is joined to it:
//! when neither holds it any more (the creator closed or vanished, and nobody is joined),
//! it is freed. A stream with no request for `idle_timeout` is closed with
//! DEADLINE_EXCEEDED, which frees what it held; TCP keepalive finds peers that vanished
//! without closing.
//!
//! ## Errors
//! A request that cannot be served gets an `error` response (google.rpc.Status, the
//! protocol's way) and the stream goes on; the world is unchanged by a refused request.
//! Stream-level statuses: UNAUTHENTICATED (token), UNAVAILABLE (the server is stopping),
//! DEADLINE_EXCEEDED (idle).

use super::proto::environment_request::Payload as Req;
use super::proto::environment_response::Payload as Resp;
use super::proto::environment_server::{Environment, EnvironmentServer};
use super::proto::rpc::Status as RpcStatus;
use super::proto::{
    CreateWorldResponse, DestroyWorldResponse, EnvironmentRequest, EnvironmentResponse,
    EnvironmentStateType, JoinWorldResponse, LeaveWorldResponse, ResetResponse, ResetWorldResponse,
    StepResponse, Tensor,
};
use super::tensor;
use super::world::{Refusal, World, WorldLimits, code};
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::sync::watch;
use tonic::{Request, Response, Status, Streaming};

/// How a server is started. Every field is a command-line option of `fvsa-env serve`.
#[derive(Debug, Clone)]
pub struct ServeConfig {
    /// Address to bind (`--host`, default 127.0.0.1). Any address other than a loopback one
    /// needs a `token`.
    pub host: String,
    /// Port (`--port`, default 50051; 0 = any free port).
    pub port: u16,
    /// Worlds alive at once (`--max-worlds`, default 64); more is RESOURCE_EXHAUSTED.
    pub max_worlds: usize,
    /// Threads a batch world steps with (`--threads`, 0 = every core).
    pub threads: usize,
    /// Environments per world (`--max-envs`, default 65 536); the engine's memory check
    /// comes on top.
    pub max_envs: usize,
    /// Largest message either way, in bytes (`--max-message-mb`, default 256 MiB).
    pub max_message_bytes: usize,
    /// A stream silent this long is closed and its worlds freed (`--idle-timeout`, s).
    pub idle_timeout: Duration,
    /// Shared secret (`--token`): every stream must send `authorization: Bearer <token>`.
    pub token: Option<String>,
    /// TLS certificate chain and private key, PEM (`--tls-cert`, `--tls-key`).
    pub tls: Option<(Vec<u8>, Vec<u8>)>,
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            host: "127.0.0.1".into(),
            port: 50051,
            max_worlds: 64,
            threads: 0,
            max_envs: 65_536,
            max_message_bytes: 256 << 20,
            idle_timeout: Duration::from_secs(600),
            token: None,
            tls: None,
        }
    }
}

impl ServeConfig {
    /// The address to bind, checked: a host that is not a loopback address needs a token.
    pub fn address(&self) -> Result<SocketAddr> {
        use std::net::ToSocketAddrs;
        let addr = (self.host.as_str(), self.port)
            .to_socket_addrs()
            .map_err(|e| Error::value("host", format!("cannot resolve {:?}: {e}", self.host)))?
            .next()
            .ok_or_else(|| {
                Error::value("host", format!("{:?} resolves to no address", self.host))
            })?;
        if !addr.ip().is_loopback() && self.token.as_deref().is_none_or(str::is_empty) {
            return Err(Error::value(
                "host",
                format!(
                    "binding {:?} (not a loopback address) needs a token (--token)",
                    self.host
                ),
            ));
        }
        for (k, v) in [("max_worlds", self.max_worlds), ("max_envs", self.max_envs)] {
            if v == 0 {
                return Err(Error::value(k, "must be >= 1, got 0"));
            }
        }
        if self.max_message_bytes < 1 << 20 {
            return Err(Error::value(
                "max_message_bytes",
                format!("must be at least 1 MiB, got {}", self.max_message_bytes),
            ));
        }
        if self.idle_timeout.is_zero() {
            return Err(Error::value("idle_timeout", "must be > 0"));
        }
        Ok(addr)
    }
}

/// A world in the registry, with who holds it.
struct Slot {
    world: Arc<Mutex<World>>,
    /// The stream that created it, while that stream is open.
    creator: Option<u64>,
    /// The stream joined to it.
    joined: Option<u64>,
}

/// State shared by every stream.
struct Shared {
    worlds: Mutex<HashMap<String, Slot>>,
    next_world: AtomicU64,
    next_stream: AtomicU64,
    cfg: ServeConfig,
    shutdown: watch::Receiver<bool>,
}

impl Shared {
    fn registry(&self) -> std::sync::MutexGuard<'_, HashMap<String, Slot>> {
        // a panic while the registry was held cannot leave it half-written (every change
        // is one insert or remove), so a poisoned lock is taken as it is
        self.worlds.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// The service of one server.
struct Service {
    shared: Arc<Shared>,
}

fn refusal(r: Refusal) -> EnvironmentResponse {
    EnvironmentResponse {
        payload: Some(Resp::Error(RpcStatus {
            code: r.code,
            message: r.message,
            details: vec![prost_types::Any {
                type_url: super::world::EXCEPTION_TYPE_URL.into(),
                value: r.exception.as_bytes().to_vec(),
            }],
        })),
    }
}

/// The type URLs of the properties extension's messages.
const PROPERTY_REQUEST_URL: &str =
    "type.googleapis.com/dm_env_rpc.v1.extensions.properties.PropertyRequest";
const PROPERTY_RESPONSE_URL: &str =
    "type.googleapis.com/dm_env_rpc.v1.extensions.properties.PropertyResponse";

/// A properties-extension request on the joined world (read and list; every property is
/// read-only).
fn property(world: &World, any: &prost_types::Any) -> std::result::Result<Resp, Refusal> {
    use super::proto::properties::{
        ListPropertyResponse, PropertyRequest, PropertyResponse, PropertySpec,
        ReadPropertyResponse, property_request, property_response,
    };
    use prost::Message;
    if any.type_url != PROPERTY_REQUEST_URL {
        return Err(Refusal::new(
            code::UNIMPLEMENTED,
            format!(
                "extension {:?} is not served (only {PROPERTY_REQUEST_URL})",
                any.type_url
            ),
        ));
    }
    let req = PropertyRequest::decode(any.value.as_slice())
        .map_err(|e| Refusal::invalid(format!("extension: not a PropertyRequest: {e}")))?;
    let payload = match req.payload {
        Some(property_request::Payload::ReadProperty(r)) => {
            property_response::Payload::ReadProperty(ReadPropertyResponse {
                value: Some(world.property(&r.key)?),
            })
        }
        Some(property_request::Payload::ListProperty(l)) => {
            if !l.key.is_empty() {
                return Err(Refusal::new(
                    code::NOT_FOUND,
                    format!("property {:?}: properties are not nested", l.key),
                ));
            }
            property_response::Payload::ListProperty(ListPropertyResponse {
                values: world
                    .property_specs()
                    .into_iter()
                    .map(|(spec, what)| PropertySpec {
                        spec: Some(spec),
                        is_readable: true,
                        is_writable: false,
                        is_listable: false,
                        description: what.into(),
                    })
                    .collect(),
            })
        }
        Some(property_request::Payload::WriteProperty(w)) => {
            return Err(Refusal {
                code: 7,
                message: format!("property {:?}: properties are read-only", w.key),
                exception: "PermissionError",
            });
        }
        None => return Err(Refusal::invalid("extension: empty PropertyRequest")),
    };
    Ok(Resp::Extension(prost_types::Any {
        type_url: PROPERTY_RESPONSE_URL.into(),
        value: PropertyResponse {
            payload: Some(payload),
        }
        .encode_to_vec(),
    }))
}

fn ok(p: Resp) -> EnvironmentResponse {
    EnvironmentResponse { payload: Some(p) }
}

/// What a stream holds.
#[derive(Default)]
struct Session {
    id: u64,
    joined: Option<String>,
    /// The joined world is a vector world (its steps are long).
    joined_vector: bool,
}

/// The `seed` of reset settings (the only one they take).
fn reset_seed(
    settings: &HashMap<String, Tensor>,
    what: &str,
) -> std::result::Result<Option<u64>, Refusal> {
    if let Some(k) = settings.keys().find(|k| k.as_str() != "seed") {
        return Err(Refusal::invalid(format!(
            "{what} got an unexpected setting '{k}' (allowed: seed)"
        )));
    }
    settings
        .get("seed")
        .map(|t| tensor::setting_u64(t, "seed"))
        .transpose()
        .map_err(Refusal::invalid)
}

fn lock(world: &Mutex<World>) -> std::sync::MutexGuard<'_, World> {
    // a world's step is checked before it changes anything, and a panic inside the engine
    // is caught by the session; the world is then dropped (see `Session::handle`)
    world.lock().unwrap_or_else(|p| p.into_inner())
}

impl Session {
    /// Whether serving `req` may take long enough to move it off the async workers.
    fn is_heavy(&self, req: &EnvironmentRequest) -> bool {
        match &req.payload {
            Some(Req::CreateWorld(_)) | Some(Req::ResetWorld(_)) => true,
            Some(Req::Step(_)) | Some(Req::Reset(_)) => self.joined_vector,
            _ => false,
        }
    }

    fn joined_world(
        &self,
        shared: &Shared,
        what: &str,
    ) -> std::result::Result<Arc<Mutex<World>>, Refusal> {
        let Some(name) = &self.joined else {
            return Err(Refusal::new(
                code::FAILED_PRECONDITION,
                format!("{what}: join a world first (JoinWorldRequest)"),
            ));
        };
        shared
            .registry()
            .get(name)
            .map(|s| s.world.clone())
            .ok_or_else(|| Refusal::new(code::NOT_FOUND, format!("{what}: world {name:?} is gone")))
    }

    fn handle(&mut self, shared: &Shared, req: EnvironmentRequest) -> EnvironmentResponse {
        let run = std::panic::AssertUnwindSafe(|| self.serve(shared, req));
        match std::panic::catch_unwind(run) {
            Ok(Ok(r)) => ok(r),
            Ok(Err(r)) => refusal(r),
            Err(_) => {
                // never reached by design; if it is, the world that was being served is
                // dropped rather than served in a state nobody checked
                if let Some(name) = self.joined.take() {
                    shared.registry().remove(&name);
                }
                refusal(Refusal::new(
                    code::INTERNAL,
                    "the engine failed on this request; the joined world was freed",
                ))
            }
        }
    }

    fn serve(
        &mut self,
        shared: &Shared,
        req: EnvironmentRequest,
    ) -> std::result::Result<Resp, Refusal> {
        let Some(payload) = req.payload else {
            return Err(Refusal::invalid("request: no payload"));
        };
        match payload {
            Req::CreateWorld(c) => {
                if shared.registry().len() >= shared.cfg.max_worlds {
                    return Err(Refusal::new(
                        code::RESOURCE_EXHAUSTED,
                        format!(
                            "CreateWorld: this server holds at most {} worlds",
                            shared.cfg.max_worlds
                        ),
                    ));
                }
                let limits = WorldLimits {
                    max_envs: shared.cfg.max_envs,
                    threads: shared.cfg.threads,
                };
                let world = World::create(&c.settings, limits)?;
                let name = format!("fvsa-{}", shared.next_world.fetch_add(1, Ordering::Relaxed));
                let mut reg = shared.registry();
                if reg.len() >= shared.cfg.max_worlds {
                    return Err(Refusal::new(
                        code::RESOURCE_EXHAUSTED,
                        format!(
                            "CreateWorld: this server holds at most {} worlds",
                            shared.cfg.max_worlds
                        ),
                    ));
                }
                reg.insert(
                    name.clone(),
                    Slot {
                        world: Arc::new(Mutex::new(world)),
                        creator: Some(self.id),
                        joined: None,
                    },
                );
                Ok(Resp::CreateWorld(CreateWorldResponse { world_name: name }))
            }
            Req::JoinWorld(j) => {
                if let Some(w) = &self.joined {
                    return Err(Refusal::new(
                        code::FAILED_PRECONDITION,
                        format!("JoinWorld: this stream is joined to world {w:?}; leave it first"),
                    ));
                }
                let mut keys: Vec<&String> = j.settings.keys().collect();
                keys.sort();
                if let Some(k) = keys.first() {
                    return Err(Refusal::invalid(format!(
                        "JoinWorld got an unexpected setting '{k}' (it takes none)"
                    )));
                }
                let mut reg = shared.registry();
                let Some(slot) = reg.get_mut(&j.world_name) else {
                    return Err(Refusal::new(
                        code::NOT_FOUND,
                        format!("JoinWorld: no world named {:?}", j.world_name),
                    ));
                };
                if slot.joined.is_some() {
                    return Err(Refusal::new(
                        code::FAILED_PRECONDITION,
                        format!(
                            "JoinWorld: world {:?} is joined by another stream",
                            j.world_name
                        ),
                    ));
                }
                slot.joined = Some(self.id);
                let w = lock(&slot.world);
                self.joined_vector = w.is_vector();
                let specs = w.specs().clone();
                drop(w);
                self.joined = Some(j.world_name);
                Ok(Resp::JoinWorld(JoinWorldResponse { specs: Some(specs) }))
            }
            Req::Step(s) => {
                let world = self.joined_world(shared, "Step")?;
                let mut w = lock(&world);
                // every requested uid is checked before the world steps
                let mut uids = Vec::with_capacity(s.requested_observations.len());
                for &uid in &s.requested_observations {
                    if !uids.contains(&uid) {
                        if uid == 0 || uid as usize > super::world::OBSERVATIONS.len() {
                            return Err(Refusal::invalid(format!(
                                "requested_observations: unknown observation uid {uid}"
                            )));
                        }
                        uids.push(uid);
                    }
                }
                let state = w.step(&s.actions)?;
                let mut observations = HashMap::with_capacity(uids.len());
                for uid in uids {
                    observations.insert(uid, w.observe(uid).map_err(Refusal::invalid)?);
                }
                Ok(Resp::Step(StepResponse {
                    state: state as i32,
                    observations,
                }))
            }
            Req::Reset(r) => {
                let world = self.joined_world(shared, "Reset")?;
                let seed = reset_seed(&r.settings, "Reset")?;
                let mut w = lock(&world);
                w.reset(seed)?;
                Ok(Resp::Reset(ResetResponse {
                    specs: Some(w.specs().clone()),
                }))
            }
            Req::ResetWorld(r) => {
                let seed = reset_seed(&r.settings, "ResetWorld")?;
                let world = shared
                    .registry()
                    .get(&r.world_name)
                    .map(|s| s.world.clone())
                    .ok_or_else(|| {
                        Refusal::new(
                            code::NOT_FOUND,
                            format!("ResetWorld: no world named {:?}", r.world_name),
                        )
                    })?;
                lock(&world).reset(seed)?;
                Ok(Resp::ResetWorld(ResetWorldResponse {}))
            }
            Req::LeaveWorld(_) => {
                self.leave(shared);
                Ok(Resp::LeaveWorld(LeaveWorldResponse {}))
            }
            Req::DestroyWorld(d) => {
                let mut reg = shared.registry();
                match reg.get(&d.world_name) {
                    None => Err(Refusal::new(
                        code::NOT_FOUND,
                        format!("DestroyWorld: no world named {:?}", d.world_name),
                    )),
                    Some(s) if s.joined.is_some() => Err(Refusal::new(
                        code::FAILED_PRECONDITION,
                        format!(
                            "DestroyWorld: world {:?} is joined; leave it first",
                            d.world_name
                        ),
                    )),
                    Some(_) => {
                        reg.remove(&d.world_name);
                        Ok(Resp::DestroyWorld(DestroyWorldResponse {}))
                    }
                }
            }
            Req::Extension(any) => {
                let world = self.joined_world(shared, "properties")?;
                let w = lock(&world);
                property(&w, &any)
            }
        }
    }

    /// Leave the joined world, freeing it if its creator has gone.
    fn leave(&mut self, shared: &Shared) {
        let Some(name) = self.joined.take() else {
            return;
        };
        let mut reg = shared.registry();
        if let Some(slot) = reg.get_mut(&name) {
            slot.joined = None;
            if slot.creator.is_none() {
                reg.remove(&name);
            }
        }
    }

    /// The stream has ended: leave, and free the worlds it created that nobody holds.
    fn close(&mut self, shared: &Shared) {
        self.leave(shared);
        let id = self.id;
        shared.registry().retain(|_, s| {
            if s.creator == Some(id) {
                s.creator = None;
            }
            s.creator.is_some() || s.joined.is_some()
        });
    }
}

/// Compare in time independent of where the strings differ.
fn same_secret(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}

#[tonic::async_trait]
impl Environment for Service {
    type ProcessStream = std::pin::Pin<
        Box<
            dyn futures_util::Stream<Item = std::result::Result<EnvironmentResponse, Status>>
                + Send,
        >,
    >;

    async fn process(
        &self,
        request: Request<Streaming<EnvironmentRequest>>,
    ) -> std::result::Result<Response<Self::ProcessStream>, Status> {
        if let Some(token) = &self.shared.cfg.token {
            let want = format!("Bearer {token}");
            let given = request
                .metadata()
                .get("authorization")
                .map(|v| v.as_bytes())
                .unwrap_or_default();
            if !same_secret(given, want.as_bytes()) {
                return Err(Status::unauthenticated(
                    "a valid token is required: send the metadata 'authorization: Bearer <token>'",
                ));
            }
        }
        if *self.shared.shutdown.borrow() {
            return Err(Status::unavailable("the server is shutting down"));
        }
        let shared = self.shared.clone();
        let state = Open {
            session: Session {
                id: shared.next_stream.fetch_add(1, Ordering::Relaxed),
                joined: None,
                joined_vector: false,
            },
            stop: shared.shutdown.clone(),
            shared,
            inbound: request.into_inner(),
            done: false,
        };
        // The stream answers each request as its response is polled: no task or channel
        // between the request and its answer, so a round trip crosses no thread it need not.
        let responses = futures_util::stream::unfold(state, |mut st| async move {
            if st.done {
                return None;
            }
            let idle = st.shared.cfg.idle_timeout;
            let next = tokio::select! {
                r = tokio::time::timeout(idle, st.inbound.message()) => Some(r),
                _ = st.stop.wait_for(|s| *s) => None,
            };
            let item = match next {
                None => Err(Status::unavailable("the server is shutting down")),
                Some(Err(_)) => Err(Status::deadline_exceeded(format!(
                    "no request for {} s: the stream is closed and its worlds are freed",
                    idle.as_secs_f64()
                ))),
                // the client closed its side
                Some(Ok(Ok(None))) => return None,
                // the request could not be read (too large, malformed, the client vanished):
                // the stream ends with that status, which a client still there receives
                Some(Ok(Err(status))) => Err(status),
                Some(Ok(Ok(Some(req)))) => {
                    let Open {
                        session, shared, ..
                    } = &mut st;
                    // a batch world's step, or building a world, may take long: it runs
                    // off the async workers; a single environment's step runs in place
                    let resp = if session.is_heavy(&req) {
                        tokio::task::block_in_place(|| session.handle(shared, req))
                    } else {
                        session.handle(shared, req)
                    };
                    Ok(resp)
                }
            };
            st.done = item.is_err();
            Some((item, st))
        });
        Ok(Response::new(Box::pin(responses)))
    }
}

/// An open stream's state; dropping it (the stream ended, however it ended) frees what the
/// session held.
struct Open {
    session: Session,
    shared: Arc<Shared>,
    stop: watch::Receiver<bool>,
    inbound: Streaming<EnvironmentRequest>,
    done: bool,
}

impl Drop for Open {
    fn drop(&mut self) {
        self.session.close(&self.shared);
    }
}

fn io(what: &str, e: std::io::Error) -> Error {
    Error::Io {
        what: what.into(),
        message: e.to_string(),
    }
}

/// How long a stop waits for clients to close their connections before it drops them.
const STOP_GRACE: Duration = Duration::from_millis(1500);

/// A running server: its address, and a clean stop.
pub struct Server {
    addr: SocketAddr,
    stop: watch::Sender<bool>,
    thread: Option<std::thread::JoinHandle<std::result::Result<(), String>>>,
    shared: Arc<Shared>,
}

impl Server {
    /// Bind and start serving on a thread of its own; returns once the address is bound
    /// (so a port in use is an error here, and port 0 gives the port chosen).
    pub fn start(cfg: ServeConfig) -> Result<Server> {
        let addr = cfg.address()?;
        let workers = std::thread::available_parallelism().map_or(2, |n| n.get().max(2));
        let rt = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(workers)
            .thread_name("fvsa-serve")
            .enable_all()
            .build()
            .map_err(|e| io("start the server's runtime", e))?;
        let listener = rt
            .block_on(tokio::net::TcpListener::bind(addr))
            .map_err(|e| io(&format!("bind {addr}"), e))?;
        let addr = listener
            .local_addr()
            .map_err(|e| io("read the bound address", e))?;
        let (stop, stop_rx) = watch::channel(false);
        let shared = Arc::new(Shared {
            worlds: Mutex::new(HashMap::new()),
            next_world: AtomicU64::new(1),
            next_stream: AtomicU64::new(1),
            cfg: cfg.clone(),
            shutdown: stop_rx.clone(),
        });
        let svc = EnvironmentServer::new(Service {
            shared: shared.clone(),
        })
        .max_decoding_message_size(cfg.max_message_bytes)
        .max_encoding_message_size(cfg.max_message_bytes);
        // Peers that vanish are found by TCP keepalive (below) and the idle timeout, not by
        // HTTP/2 pings: a client that runs its connection only while it sends a request
        // (the Rust client does) could not answer them in between.
        // Large flow-control windows: a vector world's observations (MB per step) cross in
        // a few frames instead of waiting on a window update every 64 KiB.
        let mut builder = tonic::transport::Server::builder()
            .initial_stream_window_size(16 << 20)
            .initial_connection_window_size(32 << 20);
        if let Some((cert, key)) = &cfg.tls {
            let identity = tonic::transport::Identity::from_pem(cert, key);
            builder = builder
                .tls_config(tonic::transport::ServerTlsConfig::new().identity(identity))
                .map_err(|e| Error::value("tls", e.to_string()))?;
        }
        let incoming = tonic::transport::server::TcpIncoming::from(listener)
            .with_nodelay(Some(true))
            .with_keepalive(Some(Duration::from_secs(60)));
        let mut stop_wait = stop_rx;
        let router = builder.add_service(svc);
        let thread = std::thread::Builder::new()
            .name("fvsa-serve-main".into())
            .spawn(move || {
                let mut grace_wait = stop_wait.clone();
                let serve = router.serve_with_incoming_shutdown(incoming, async move {
                    let _ = stop_wait.wait_for(|s| *s).await;
                });
                // Graceful shutdown waits for every connection to close; a client that
                // does not read (its stream has its UNAVAILABLE status already) is given
                // STOP_GRACE, then its connection is dropped.
                let r = rt.block_on(async move {
                    tokio::select! {
                        r = serve => r,
                        _ = async move {
                            let _ = grace_wait.wait_for(|s| *s).await;
                            tokio::time::sleep(STOP_GRACE).await;
                        } => Ok(()),
                    }
                });
                rt.shutdown_timeout(Duration::from_secs(1));
                r.map_err(|e| format!("the server stopped with an error: {e}"))
            })
            .map_err(|e| io("start the server thread", e))?;
        Ok(Server {
            addr,
            stop,
            thread: Some(thread),
            shared,
        })
    }

    /// The bound address.
    pub fn address(&self) -> SocketAddr {
        self.addr
    }

    /// Worlds alive now.
    pub fn worlds(&self) -> usize {
        self.shared.registry().len()
    }

    /// Whether the server is still serving.
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stop: every open stream is closed with UNAVAILABLE after the request it is serving
    /// (never half-way through a step), then the server waits for the connections to end.
    pub fn stop(&mut self) -> Result<()> {
        let _ = self.stop.send(true);
        match self.thread.take() {
            None => Ok(()),
            Some(t) => match t.join() {
                Ok(r) => r.map_err(|e| Error::Io {
                    what: "serve".into(),
                    message: e,
                }),
                Err(_) => Err(Error::Io {
                    what: "serve".into(),
                    message: "the server thread panicked".into(),
                }),
            },
        }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.stop();
    }
}

/// The state a world's step leaves, by the protocol's names (for logs and tests).
pub fn state_name(s: EnvironmentStateType) -> &'static str {
    s.as_str_name()
}
