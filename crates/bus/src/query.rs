//! Typed queryables and queries: request/response over Zenoh.

use std::marker::PhantomData;
use std::time::Duration;

use tracing::warn;
use ugrasp_msgs::{decode, encode, Message};
use zenoh::handlers::FifoChannelHandler;
use zenoh::query::Query;

use crate::error::{zenoh_err, Error, Result};
use crate::pubsub::{encoding_of, Bus};

/// A service: its path under the namespace and its request and response types.
#[derive(Debug)]
pub struct Service<Req, Resp> {
    /// Path under the namespace.
    pub path: &'static str,
    _types: PhantomData<fn(Req) -> Resp>,
}

impl<Req, Resp> Clone for Service<Req, Resp> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<Req, Resp> Copy for Service<Req, Resp> {}

impl<Req: Message, Resp: Message> Service<Req, Resp> {
    /// A service at `path`.
    pub const fn new(path: &'static str) -> Self {
        Self { path, _types: PhantomData }
    }
}

/// Serves requests on one key.
#[derive(Debug)]
pub struct Queryable<Req, Resp> {
    inner: zenoh::query::Queryable<FifoChannelHandler<Query>>,
    key: String,
    bus: Bus,
    _types: PhantomData<fn(Req) -> Resp>,
}

/// One request, to be answered once with [`Request::reply`] or [`Request::reply_err`].
#[derive(Debug)]
pub struct Request<Req, Resp> {
    query: Query,
    key: String,
    /// The decoded request.
    pub msg: Req,
    _resp: PhantomData<fn(Resp)>,
}

impl<Req: Message, Resp: Message> Request<Req, Resp> {
    /// Answers with a response.
    pub async fn reply(self, resp: &Resp) -> Result<()> {
        let bytes = encode(resp).map_err(|source| Error::Encode { key: self.key.clone(), source })?;
        self.query
            .reply(self.key.clone(), bytes)
            .encoding(encoding_of::<Resp>())
            .await
            .map_err(zenoh_err("replying", &self.key))
    }

    /// Answers with an error that the caller sees as [`Error::Refused`].
    pub async fn reply_err(self, reason: &str) -> Result<()> {
        self.query.reply_err(reason.to_owned()).await.map_err(zenoh_err("replying with an error", &self.key))
    }
}

impl Bus {
    /// Declares a queryable for a service of the namespace.
    pub async fn queryable<Req: Message, Resp: Message>(
        &self,
        service: Service<Req, Resp>,
    ) -> Result<Queryable<Req, Resp>> {
        self.queryable_at(self.namespace().key(service.path)).await
    }

    /// Declares a queryable on any key.
    pub async fn queryable_at<Req: Message, Resp: Message>(&self, key: String) -> Result<Queryable<Req, Resp>> {
        let inner =
            self.session().declare_queryable(key.clone()).await.map_err(zenoh_err("declaring queryable", &key))?;
        Ok(Queryable { inner, key, bus: self.clone(), _types: PhantomData })
    }

    /// Sends a request to a service of the namespace and waits for the first answer.
    pub async fn query<Req: Message, Resp: Message>(
        &self,
        service: Service<Req, Resp>,
        req: &Req,
        timeout: Duration,
    ) -> Result<Resp> {
        self.query_at(self.namespace().key(service.path), req, timeout).await
    }

    /// Sends a request to any key and waits for the first answer.
    pub async fn query_at<Req: Message, Resp: Message>(
        &self,
        key: String,
        req: &Req,
        timeout: Duration,
    ) -> Result<Resp> {
        let bytes = encode(req).map_err(|source| Error::Encode { key: key.clone(), source })?;
        let replies = self
            .session()
            .get(key.clone())
            .payload(bytes)
            .encoding(encoding_of::<Req>())
            .timeout(timeout)
            .await
            .map_err(zenoh_err("querying", &key))?;
        let Ok(reply) = replies.recv_async().await else {
            return Err(Error::NoReply { key, timeout });
        };
        match reply.result() {
            Ok(sample) => decode(&sample.payload().to_bytes()).map_err(|source| Error::Decode {
                key: sample.key_expr().as_str().to_owned(),
                type_name: Resp::DEFINITION.name,
                source,
            }),
            Err(err) => Err(Error::Refused {
                key,
                reason: err
                    .payload()
                    .try_to_string()
                    .map(|s| s.into_owned())
                    .unwrap_or_else(|_| "(binary error)".into()),
            }),
        }
    }
}

impl<Req: Message, Resp: Message> Queryable<Req, Resp> {
    /// The next request whose payload decodes; `None` once the session is closed.
    ///
    /// A request that does not decode is answered with an error naming the reason, counted,
    /// and skipped.
    pub async fn recv(&self) -> Option<Request<Req, Resp>> {
        loop {
            let query = self.inner.handler().recv_async().await.ok()?;
            let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
            match decode::<Req>(&bytes) {
                Ok(msg) => {
                    self.bus.stats().count_received();
                    return Some(Request { query, key: self.key.clone(), msg, _resp: PhantomData });
                }
                Err(e) => {
                    let reason = format!(
                        "'{}': request of {} bytes is not a {}: {e}",
                        self.key,
                        bytes.len(),
                        Req::DEFINITION.name
                    );
                    self.bus.stats().count_decode_error(&self.key, reason.clone());
                    if let Err(e) = query.reply_err(reason).await {
                        warn!("replying to '{}': {e}", self.key);
                    }
                }
            }
        }
    }

    /// The key served.
    pub fn key(&self) -> &str {
        &self.key
    }
}
