//! A dm_env_rpc client stream in Rust (tonic): what the Python clients use as their fast
//! transport (`transport="native"`), and what Rust programs can use as they are. One
//! request, one response, in order, as the protocol's `Process` stream has it.

use super::proto::{EnvironmentRequest, EnvironmentResponse};
use crate::error::{Error, Result};
use bytes::{Buf, BufMut, Bytes};
use std::time::Duration;
use tokio::sync::mpsc;
use tokio_stream::wrappers::ReceiverStream;
use tonic::codec::{Codec, DecodeBuf, Decoder, EncodeBuf, Encoder};
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

/// How a client reaches its server.
#[derive(Debug, Clone, Default)]
pub struct ClientConfig {
    /// "host:port".
    pub address: String,
    /// Sent as `authorization: Bearer <token>`.
    pub token: Option<String>,
    /// TLS: `Some(None)` trusts the system's roots, `Some(Some(pem))` that certificate.
    pub tls: Option<Option<Vec<u8>>>,
    /// How long to wait for the connection.
    pub timeout: Duration,
}

/// A client's own single-threaded runtime: its connection's HTTP/2 task runs on the
/// caller's thread while a request travels, so a round trip crosses no other thread of
/// this process. Between requests nothing runs, and nothing needs to: the server does not
/// ping (its keepalive is TCP's).
fn runtime() -> Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(|e| Error::Io {
            what: "start the client runtime".into(),
            message: e.to_string(),
        })
}

/// The protocol's name of a gRPC status code.
fn code_name(c: tonic::Code) -> &'static str {
    use tonic::Code::*;
    match c {
        Ok => "OK",
        Cancelled => "CANCELLED",
        Unknown => "UNKNOWN",
        InvalidArgument => "INVALID_ARGUMENT",
        DeadlineExceeded => "DEADLINE_EXCEEDED",
        NotFound => "NOT_FOUND",
        AlreadyExists => "ALREADY_EXISTS",
        PermissionDenied => "PERMISSION_DENIED",
        ResourceExhausted => "RESOURCE_EXHAUSTED",
        FailedPrecondition => "FAILED_PRECONDITION",
        Aborted => "ABORTED",
        OutOfRange => "OUT_OF_RANGE",
        Unimplemented => "UNIMPLEMENTED",
        Internal => "INTERNAL",
        Unavailable => "UNAVAILABLE",
        DataLoss => "DATA_LOSS",
        Unauthenticated => "UNAUTHENTICATED",
    }
}

fn broken(address: &str, s: &tonic::Status) -> Error {
    let code = code_name(s.code());
    let what = format!("the FVSA server at {address}");
    if s.code() == tonic::Code::Unauthenticated {
        Error::Unauthenticated {
            what,
            message: s.message().to_string(),
        }
    } else {
        Error::Connection {
            what,
            message: format!("closed the stream ({code}: {})", s.message()),
        }
    }
}

/// An error with its sources, "a: b: c".
fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut src = e.source();
    while let Some(s) = src {
        out.push_str(": ");
        out.push_str(&s.to_string());
        src = s.source();
    }
    out
}

/// Messages carried as their serialized bytes: a caller that has them serialized already
/// (the Python clients) sends and receives them with no decoding and re-encoding here.
#[derive(Debug, Clone, Copy, Default)]
struct RawCodec;

impl Codec for RawCodec {
    type Encode = Bytes;
    type Decode = Bytes;
    type Encoder = RawCodec;
    type Decoder = RawCodec;
    fn encoder(&mut self) -> RawCodec {
        RawCodec
    }
    fn decoder(&mut self) -> RawCodec {
        RawCodec
    }
}

impl Encoder for RawCodec {
    type Item = Bytes;
    type Error = tonic::Status;
    fn encode(
        &mut self,
        item: Bytes,
        dst: &mut EncodeBuf<'_>,
    ) -> std::result::Result<(), tonic::Status> {
        dst.put_slice(&item);
        Ok(())
    }
}

impl Decoder for RawCodec {
    type Item = Bytes;
    type Error = tonic::Status;
    fn decode(
        &mut self,
        src: &mut DecodeBuf<'_>,
    ) -> std::result::Result<Option<Bytes>, tonic::Status> {
        Ok(Some(src.copy_to_bytes(src.remaining())))
    }
}

/// HTTP/2 flow-control windows of a client's connection and streams: a vector world's
/// observations (MB per step) then cross in a few frames instead of waiting on window
/// updates every 64 KiB.
const STREAM_WINDOW: u32 = 16 << 20;
const CONNECTION_WINDOW: u32 = 32 << 20;

/// One open `Process` stream.
pub struct Client {
    rt: tokio::runtime::Runtime,
    address: String,
    tx: Option<mpsc::Sender<Bytes>>,
    rx: Option<tonic::Streaming<Bytes>>,
}

impl Client {
    /// Connect and open the stream (a wrong token is refused here).
    pub fn connect(cfg: &ClientConfig) -> Result<Client> {
        let rt = runtime()?;
        let conn_err = |message: String| Error::Connection {
            what: format!("server {}", cfg.address),
            message,
        };
        let scheme = if cfg.tls.is_some() { "https" } else { "http" };
        let mut ep = Endpoint::from_shared(format!("{scheme}://{}", cfg.address))
            .map_err(|e| Error::value("server", format!("{:?}: {e}", cfg.address)))?
            .connect_timeout(cfg.timeout)
            .initial_stream_window_size(STREAM_WINDOW)
            .initial_connection_window_size(CONNECTION_WINDOW)
            .tcp_nodelay(true);
        if let Some(roots) = &cfg.tls {
            let host = cfg
                .address
                .rsplit_once(':')
                .map_or(cfg.address.as_str(), |(h, _)| h)
                .trim_start_matches('[')
                .trim_end_matches(']');
            let mut tls = ClientTlsConfig::new().domain_name(host.to_string());
            tls = match roots {
                Some(pem) => tls.ca_certificate(Certificate::from_pem(pem)),
                None => tls.with_native_roots(),
            };
            ep = ep
                .tls_config(tls)
                .map_err(|e| Error::value("tls", e.to_string()))?;
        }
        let address = cfg.address.clone();
        let token = cfg.token.clone();
        let timeout = cfg.timeout;
        let (address, tx, rx) = rt.block_on(async move {
            let channel: Channel = tokio::time::timeout(timeout, ep.connect())
                .await
                .map_err(|_| {
                    conn_err(format!(
                        "no FVSA environment server answered within {} s",
                        timeout.as_secs_f64()
                    ))
                })?
                .map_err(|e| {
                    conn_err(format!(
                        "no FVSA environment server answered ({})",
                        chain(&e)
                    ))
                })?;
            let mut client = tonic::client::Grpc::new(channel)
                .max_decoding_message_size(usize::MAX)
                .max_encoding_message_size(usize::MAX);
            let (tx, rx) = mpsc::channel::<Bytes>(2);
            let mut req = tonic::Request::new(ReceiverStream::new(rx));
            if let Some(t) = token {
                let v = format!("Bearer {t}")
                    .parse()
                    .map_err(|_| Error::value("token", "must be printable ASCII"))?;
                req.metadata_mut().insert("authorization", v);
            }
            client.ready().await.map_err(|e| {
                conn_err(format!(
                    "no FVSA environment server answered ({})",
                    chain(&e)
                ))
            })?;
            let path = tonic::codegen::http::uri::PathAndQuery::from_static(
                "/dm_env_rpc.v1.Environment/Process",
            );
            let rx = client
                .streaming(req, path, RawCodec)
                .await
                .map_err(|s| broken(&address, &s))?
                .into_inner();
            Ok::<_, Error>((address, tx, rx))
        })?;
        Ok(Client {
            rt,
            address,
            tx: Some(tx),
            rx: Some(rx),
        })
    }

    /// Send one request and wait for its response.
    pub fn send(&mut self, req: EnvironmentRequest) -> Result<EnvironmentResponse> {
        use prost::Message;
        let raw = self.send_bytes(Bytes::from(req.encode_to_vec()))?;
        EnvironmentResponse::decode(raw).map_err(|e| Error::Connection {
            what: format!("the FVSA server at {}", self.address),
            message: format!("sent a response that is no EnvironmentResponse: {e}"),
        })
    }

    /// Send one serialized `EnvironmentRequest` and return the serialized response.
    pub fn send_bytes(&mut self, req: Bytes) -> Result<Bytes> {
        let closed = || Error::Connection {
            what: format!("the connection to {}", self.address),
            message: "is closed".into(),
        };
        let (Some(tx), Some(rx)) = (self.tx.as_ref(), self.rx.as_mut()) else {
            return Err(closed());
        };
        let address = &self.address;
        let r = self.rt.block_on(async {
            if tx.send(req).await.is_err() {
                // the request stream is gone: the response stream says why
                return match rx.message().await {
                    Err(s) => Err(broken(address, &s)),
                    _ => Err(Error::Connection {
                        what: format!("the FVSA server at {address}"),
                        message: "ended the stream".into(),
                    }),
                };
            }
            match rx.message().await {
                Ok(Some(r)) => Ok(r),
                Ok(None) => Err(Error::Connection {
                    what: format!("the FVSA server at {address}"),
                    message: "ended the stream".into(),
                }),
                Err(s) => Err(broken(address, &s)),
            }
        });
        if r.is_err() {
            self.close();
        }
        r
    }

    /// Close the stream: the server frees what it held for this client.
    pub fn close(&mut self) {
        let (tx, rx) = (self.tx.take(), self.rx.take());
        if tx.is_none() && rx.is_none() {
            return;
        }
        // ending the request stream (and cancelling the call) is sent by the connection's
        // task, which runs only inside the runtime: give it a few turns
        self.rt.block_on(async move {
            drop(tx);
            drop(rx);
            for _ in 0..8 {
                tokio::task::yield_now().await;
            }
        });
    }
}

impl Drop for Client {
    fn drop(&mut self) {
        self.close();
    }
}
