//! Typed queryables and queries: request/response over Zenoh.

use std::marker::PhantomData;
use std::time::Duration;

use tracing::warn;
use ugrasp_msgs::{decode, encode, Message, ServiceDefinition};
use zenoh::handlers::FifoChannelHandler;
use zenoh::query::{ConsolidationMode, Query, QueryTarget};

use crate::error::{zenoh_err, Error, Result};
use crate::pubsub::{cdr_encoding, encoding_of, Bus, Entity};
use crate::ros2::{Attachment, EntityKind};

/// A service: its path under the namespace, its ROS 2 service type, and its request and
/// response types (the service type's two halves).
#[derive(Debug)]
pub struct Service<Req, Resp> {
    /// Path under the namespace.
    pub path: &'static str,
    /// The ROS 2 service type (`ugrasp_msgs/srv/QueryNormals`).
    pub definition: &'static ServiceDefinition,
    _types: PhantomData<fn(Req) -> Resp>,
}

impl<Req, Resp> Clone for Service<Req, Resp> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<Req, Resp> Copy for Service<Req, Resp> {}

impl<Req: Message, Resp: Message> Service<Req, Resp> {
    /// A service at `path` of the service type `definition`, whose request is a `Req` and
    /// response a `Resp`.
    pub const fn new(path: &'static str, definition: &'static ServiceDefinition) -> Self {
        Self { path, definition, _types: PhantomData }
    }
}

/// Serves requests on one key.
#[derive(Debug)]
pub struct Queryable<Req, Resp> {
    inner: zenoh::query::Queryable<FifoChannelHandler<Query>>,
    key: String,
    bus: Bus,
    /// The ROS 2 service server (ROS 2's layout): its token.
    _entity: Option<Entity>,
    _types: PhantomData<fn(Req) -> Resp>,
}

/// One request, to be answered once with [`Request::reply`] or [`Request::reply_err`].
#[derive(Debug)]
pub struct Request<Req, Resp> {
    query: Query,
    key: String,
    /// The decoded request.
    pub msg: Req,
    /// rmw_zenoh's attachment of the request (the client's GID and sequence number), which
    /// the reply echoes.
    pub attachment: Option<Attachment>,
    _resp: PhantomData<fn(Resp)>,
}

impl<Req: Message, Resp: Message> Request<Req, Resp> {
    /// Answers with a response.
    pub async fn reply(self, resp: &Resp) -> Result<()> {
        let bytes = encode(resp).map_err(|source| Error::Encode { key: self.key.clone(), source })?;
        // The request's number and client, stamped with the reply's time.
        let attachment = self.attachment.map(|a| Attachment::now(a.sequence_number, a.source_gid).encode());
        self.query
            .reply(self.key.clone(), bytes)
            .encoding(encoding_of::<Resp>())
            .attachment(attachment)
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
        self.queryable_at(self.namespace().service_key(service.path, service.definition)).await
    }

    /// Declares a queryable on any key. In ROS 2's layout it is complete (it answers for all of
    /// its key, as rmw_zenoh's servers are) and a service key gets a server's token.
    pub async fn queryable_at<Req: Message, Resp: Message>(&self, key: String) -> Result<Queryable<Req, Resp>> {
        let ros2 = self.namespace().layout() != crate::KeyLayout::Ugrasp;
        let inner = self
            .session()
            .declare_queryable(key.clone())
            .complete(ros2)
            .await
            .map_err(zenoh_err("declaring queryable", &key))?;
        let entity = self.declare_entity(&key, EntityKind::ServiceServer, QUERY_DEPTH).await?;
        Ok(Queryable { inner, key, bus: self.clone(), _entity: entity, _types: PhantomData })
    }

    /// A client of a service of the namespace, for many calls (in ROS 2's layout it holds a
    /// client's token and numbers its requests).
    pub async fn client<Req: Message, Resp: Message>(&self, service: Service<Req, Resp>) -> Result<Client<Req, Resp>> {
        self.client_at(self.namespace().service_key(service.path, service.definition)).await
    }

    /// A client of any key.
    pub async fn client_at<Req: Message, Resp: Message>(&self, key: String) -> Result<Client<Req, Resp>> {
        Ok(Client { raw: self.raw_client(key).await?, _types: PhantomData })
    }

    /// A client of any key that sends and takes encoded messages (`ugrasp call`).
    pub async fn raw_client(&self, key: String) -> Result<RawClient> {
        let entity = self.declare_entity(&key, EntityKind::ServiceClient, QUERY_DEPTH).await?;
        Ok(RawClient { bus: self.clone(), key, entity })
    }

    /// Sends a request to a service of the namespace and waits for the first answer (a
    /// client for one call: [`Bus::client`] keeps one for many).
    pub async fn query<Req: Message, Resp: Message>(
        &self,
        service: Service<Req, Resp>,
        req: &Req,
        timeout: Duration,
    ) -> Result<Resp> {
        self.client(service).await?.call(req, timeout).await
    }

    /// Sends a request to any key and waits for the first answer.
    pub async fn query_at<Req: Message, Resp: Message>(
        &self,
        key: String,
        req: &Req,
        timeout: Duration,
    ) -> Result<Resp> {
        self.client_at(key).await?.call(req, timeout).await
    }
}

/// The history depth a server or client announces (rmw's default).
const QUERY_DEPTH: usize = 10;

/// Calls one service key.
#[derive(Debug)]
pub struct Client<Req, Resp> {
    raw: RawClient,
    _types: PhantomData<fn(Req) -> Resp>,
}

impl<Req: Message, Resp: Message> Client<Req, Resp> {
    /// Sends a request and waits for the first answer.
    pub async fn call(&self, req: &Req, timeout: Duration) -> Result<Resp> {
        let bytes = encode(req).map_err(|source| Error::Encode { key: self.raw.key.clone(), source })?;
        let (key, answer) = self.raw.call_bytes(bytes, Req::DEFINITION.name, timeout).await?;
        decode(&answer).map_err(|source| Error::Decode { key, type_name: Resp::DEFINITION.name, source })
    }

    /// The key called.
    pub fn key(&self) -> &str {
        self.raw.key()
    }
}

/// Calls one key with encoded requests; in ROS 2's layout as rmw_zenoh's clients do (token,
/// numbered requests with the client's GID, complete servers only).
#[derive(Debug)]
pub struct RawClient {
    bus: Bus,
    key: String,
    entity: Option<Entity>,
}

impl RawClient {
    /// Sends an encoded request of the ROS 2 type `request_type` and waits for the first
    /// answer: the key it came on and its bytes.
    pub async fn call_bytes(&self, bytes: Vec<u8>, request_type: &str, timeout: Duration) -> Result<(String, Vec<u8>)> {
        let key = &self.key;
        let encoding = cdr_encoding(request_type);
        let mut get = self.bus.session().get(key.clone()).payload(bytes).encoding(encoding).timeout(timeout);
        if let Some(entity) = &self.entity {
            get = get.attachment(entity.next_attachment().encode());
            // rmw_zenoh's clients ask complete servers only, and take every reply as it comes.
            if entity.is_service() {
                get = get.target(QueryTarget::AllComplete).consolidation(ConsolidationMode::None);
            }
        }
        let replies = get.await.map_err(zenoh_err("querying", key))?;
        let Ok(reply) = replies.recv_async().await else {
            return Err(Error::NoReply { key: key.clone(), timeout });
        };
        match reply.result() {
            Ok(sample) => Ok((sample.key_expr().as_str().to_owned(), sample.payload().to_bytes().into_owned())),
            Err(err) => Err(Error::Refused {
                key: key.clone(),
                reason: err
                    .payload()
                    .try_to_string()
                    .map(|s| s.into_owned())
                    .unwrap_or_else(|_| "(binary error)".into()),
            }),
        }
    }

    /// The key called.
    pub fn key(&self) -> &str {
        &self.key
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
            let attachment = query.attachment().and_then(|a| Attachment::decode(&a.to_bytes()).ok());
            match decode::<Req>(&bytes) {
                Ok(msg) => {
                    self.bus.stats().count_received();
                    return Some(Request { query, key: self.key.clone(), msg, attachment, _resp: PhantomData });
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
