//! Typed publishers and subscribers over a Zenoh session.

use std::marker::PhantomData;
use std::sync::atomic::{AtomicI64, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ugrasp_msgs::{decode, encode, Message};
use zenoh::bytes::Encoding;
use zenoh::handlers::{FifoChannel, FifoChannelHandler, RingChannel, RingChannelHandler};
use zenoh::liveliness::LivelinessToken;
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};

use crate::error::{zenoh_err, Error, Result};
use crate::ros2::{self, Attachment, EntityKind, Token};
use crate::stats::NodeStats;
use crate::topic::{Delivery, KeyLayout, Namespace, Topic};

/// The Zenoh encoding of a message type: CDR with the ROS 2 type name as schema.
pub fn encoding_of<M: Message>() -> Encoding {
    cdr_encoding(M::DEFINITION.name)
}

/// The Zenoh encoding of CDR messages of the ROS 2 type `type_name`.
pub fn cdr_encoding(type_name: &str) -> Encoding {
    Encoding::APPLICATION_CDR.with_schema(type_name)
}

/// The ROS 2 type name carried by a sample's encoding, if it is CDR with a schema.
pub fn type_name_of(encoding: &Encoding) -> Option<String> {
    let text = encoding.to_string();
    let (mime, schema) = text.split_once(';')?;
    (mime == "application/cdr" && !schema.is_empty()).then(|| schema.to_owned())
}

/// The ROS 2 type of a sample of `ns`'s graph: the one its key names (ROS 2's layout), else its
/// encoding's.
pub fn type_of_sample(ns: &Namespace, sample: &Sample) -> Option<String> {
    ns.type_of_key(sample.key_expr().as_str()).or_else(|| type_name_of(sample.encoding()))
}

/// A session, the namespace it works in, the node it speaks for and the counters its traffic
/// feeds.
#[derive(Clone, Debug)]
pub struct Bus {
    session: zenoh::Session,
    namespace: Namespace,
    stats: Arc<NodeStats>,
    identity: Arc<Identity>,
}

/// Who a bus's entities belong to in ROS 2's graph: the node's name, and the counter that gives
/// each publisher, subscription, server and client its id (as rmw_zenoh counts them per session).
#[derive(Debug)]
struct Identity {
    node: String,
    next_entity: AtomicU32,
}

impl Identity {
    fn new(node: String) -> Arc<Self> {
        // Id 0 is the node's own.
        Arc::new(Self { node, next_entity: AtomicU32::new(1) })
    }
}

/// What a ROS 2 entity carries while it lives: its token, its GID, and the number of its
/// samples or requests so far.
#[derive(Debug)]
pub(crate) struct Entity {
    _token: Option<LivelinessToken>,
    gid: [u8; 16],
    sequence: AtomicI64,
    /// A server or client of a service key (not of a topic key, as node statuses are served).
    service: bool,
}

impl Entity {
    fn new(token: Option<LivelinessToken>, gid: [u8; 16], service: bool) -> Self {
        Self { _token: token, gid, sequence: AtomicI64::new(0), service }
    }

    /// True for a server or client of a ROS 2 service.
    pub(crate) fn is_service(&self) -> bool {
        self.service
    }

    /// The attachment of the entity's next sample or request (numbered from 1).
    pub(crate) fn next_attachment(&self) -> Attachment {
        Attachment::now(self.sequence.fetch_add(1, Ordering::Relaxed) + 1, self.gid)
    }
}

/// How a subscriber buffers samples it has not read yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Buffering {
    /// Keep only the newest sample (frames: never work on a stale one).
    Latest,
    /// Keep up to this many in arrival order. A full queue holds up delivery on the whole
    /// session (Zenoh's FIFO handler waits for room), so read every queued subscriber often.
    Queue(usize),
}

impl Bus {
    /// A bus over an open session, speaking for a tool node (`ugrasp_<pid>`) until
    /// [`Bus::for_node`] names another.
    pub fn new(session: zenoh::Session, namespace: Namespace) -> Self {
        let node = format!("ugrasp_{}", std::process::id());
        Self { session, namespace, stats: Arc::default(), identity: Identity::new(node) }
    }

    /// The same session and counters, speaking for the node `name` (the name in ROS 2's tokens).
    pub fn for_node(self, name: &str) -> Self {
        Self { identity: Identity::new(name.to_owned()), ..self }
    }

    /// The node the bus speaks for.
    pub fn node_name(&self) -> &str {
        &self.identity.node
    }

    /// The session.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The namespace.
    pub fn namespace(&self) -> &Namespace {
        &self.namespace
    }

    /// The traffic counters.
    pub fn stats(&self) -> &Arc<NodeStats> {
        &self.stats
    }

    /// The ROS 2 token of an entity of this bus's node; `None` in ugrasp's layout.
    pub(crate) fn token(&self, kind: EntityKind, endpoint: Option<ros2::Endpoint>) -> Option<Token> {
        let KeyLayout::Ros2 { domain_id } = self.namespace.layout() else { return None };
        let entity_id = match kind {
            EntityKind::Node => 0,
            _ => self.identity.next_entity.fetch_add(1, Ordering::Relaxed),
        };
        Some(Token {
            domain_id,
            zid: self.session.zid().to_string(),
            node_id: 0,
            entity_id,
            kind,
            enclave: "/".into(),
            namespace: self.namespace.ros_namespace(),
            node: self.identity.node.clone(),
            endpoint,
        })
    }

    /// Declares the ROS 2 entity a key stands for (in ROS 2's layout): its liveliness token
    /// when the key names a type that fits the kind (a message for publishers and
    /// subscriptions, a service for servers and clients), and its GID. `None` in ugrasp's layout.
    pub(crate) async fn declare_entity(&self, key: &str, kind: EntityKind, depth: usize) -> Result<Option<Entity>> {
        let KeyLayout::Ros2 { domain_id } = self.namespace.layout() else { return Ok(None) };
        let wants_service = matches!(kind, EntityKind::ServiceServer | EntityKind::ServiceClient);
        let parsed = (!key.contains('*'))
            .then(|| ros2::parse_data_key(domain_id, key))
            .flatten()
            .filter(|k| k.type_name.contains("/srv/") == wants_service);
        let Some(parsed) = parsed else {
            // A pattern, or a status queryable on a topic key: no ROS 2 entity to announce, but
            // samples and requests still carry a GID.
            let token = self.token(kind, None).expect("ROS 2 layout");
            return Ok(Some(Entity::new(None, token.gid(), false)));
        };
        let endpoint = ros2::Endpoint {
            name: parsed.name,
            type_name: parsed.type_name,
            type_hash: parsed.type_hash,
            qos: ros2::qos_text(true, depth),
        };
        let token = self.token(kind, Some(endpoint)).expect("ROS 2 layout");
        let token_key = token.key();
        let declared = self
            .session
            .liveliness()
            .declare_token(token_key.clone())
            .await
            .map_err(zenoh_err("declaring liveliness token", &token_key))?;
        Ok(Some(Entity::new(Some(declared), token.gid(), wants_service)))
    }

    /// Declares a publisher on a topic of the namespace.
    pub async fn publisher<M: Message>(&self, topic: Topic<M>) -> Result<Publisher<M>> {
        self.publisher_at(self.namespace.topic_key(&topic), topic.delivery).await
    }

    /// Declares a publisher on any key.
    pub async fn publisher_at<M: Message>(&self, key: String, delivery: Delivery) -> Result<Publisher<M>> {
        let raw = self.raw_publisher(key, M::DEFINITION.name, delivery).await?;
        Ok(Publisher { raw, _msg: PhantomData })
    }

    /// Declares a publisher of already encoded messages of the ROS 2 type `type_name` on any
    /// key (tools that publish what they do not know at compile time: `pub`, replay).
    pub async fn raw_publisher(&self, key: String, type_name: &str, delivery: Delivery) -> Result<RawPublisher> {
        let congestion = match delivery {
            Delivery::Block => CongestionControl::Block,
            Delivery::Drop => CongestionControl::Drop,
        };
        let inner = self
            .session
            .declare_publisher(key.clone())
            .encoding(cdr_encoding(type_name))
            .congestion_control(congestion)
            .await
            .map_err(zenoh_err("declaring publisher", &key))?;
        let entity = self.declare_entity(&key, EntityKind::Publisher, PUBLISHER_DEPTH).await?;
        Ok(RawPublisher { inner, key, stats: self.stats.clone(), entity })
    }

    /// True when something subscribes to `path` under the namespace: Zenoh's matching status
    /// in ugrasp's layout, a subscription's liveliness token in ROS 2's (as ROS 2's graph sees it).
    pub async fn has_subscribers_on(&self, path: &str) -> Result<bool> {
        if let KeyLayout::Ros2 { domain_id } = self.namespace.layout() {
            let name = ros2::mangle(&self.namespace.ros_name(path));
            let pattern = format!("{}/{domain_id}/*/*/*/MS/*/*/*/{name}/**", ros2::LIVELINESS_PREFIX);
            let replies = self
                .session
                .liveliness()
                .get(&pattern)
                .timeout(Duration::from_secs(1))
                .await
                .map_err(zenoh_err("querying liveliness", &pattern))?;
            while let Ok(reply) = replies.recv_async().await {
                if reply.result().is_ok() {
                    return Ok(true);
                }
            }
            return Ok(false);
        }
        let key = self.namespace.key(path);
        let publisher =
            self.session.declare_publisher(key.clone()).await.map_err(zenoh_err("declaring publisher", &key))?;
        let matching = publisher.matching_status().await.map(|s| s.matching()).unwrap_or(false);
        let _ = publisher.undeclare().await;
        Ok(matching)
    }

    /// Declares a subscriber on a topic of the namespace.
    pub async fn subscriber<M: Message>(&self, topic: Topic<M>, buffering: Buffering) -> Result<Subscriber<M>> {
        self.subscriber_at(self.namespace.topic_key(&topic), buffering).await
    }

    /// Declares a subscriber on any key expression.
    pub async fn subscriber_at<M: Message>(&self, key: String, buffering: Buffering) -> Result<Subscriber<M>> {
        let declare = self.session.declare_subscriber(key.clone());
        let err = zenoh_err("declaring subscriber", &key);
        let inner = match buffering {
            Buffering::Latest => declare.with(RingChannel::new(1)).await.map(Handler::Ring),
            Buffering::Queue(n) => declare.with(FifoChannel::new(n.max(1))).await.map(Handler::Fifo),
        }
        .map_err(err)?;
        let depth = match buffering {
            Buffering::Latest => 1,
            Buffering::Queue(n) => n.max(1),
        };
        let entity = self.declare_entity(&key, EntityKind::Subscription, depth).await?;
        Ok(Subscriber { inner, key, stats: self.stats.clone(), entity, _msg: PhantomData })
    }
}

/// The history depth a publisher announces (rmw's default).
const PUBLISHER_DEPTH: usize = 10;

/// A publisher of one message type on one key.
#[derive(Debug)]
pub struct Publisher<M> {
    raw: RawPublisher,
    _msg: PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> {
    /// Encodes and publishes a message.
    pub async fn put(&self, msg: &M) -> Result<()> {
        let bytes = encode(msg).map_err(|source| Error::Encode { key: self.raw.key.clone(), source })?;
        self.raw.put_bytes(bytes).await
    }

    /// The key it publishes on.
    pub fn key(&self) -> &str {
        self.raw.key()
    }

    /// True if at least one subscriber matches this publisher now.
    pub async fn has_subscribers(&self) -> bool {
        self.raw.has_subscribers().await
    }
}

/// A publisher of encoded messages on one key, with the attachment ROS 2's layout wants.
#[derive(Debug)]
pub struct RawPublisher {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
    stats: Arc<NodeStats>,
    /// The ROS 2 publisher (ROS 2's layout): its token, and what its attachments carry.
    entity: Option<Entity>,
}

impl RawPublisher {
    /// Publishes an encoded message (CDR with its encapsulation header) as it is.
    pub async fn put_bytes(&self, bytes: Vec<u8>) -> Result<()> {
        let attachment = self.entity.as_ref().map(|e| e.next_attachment().encode());
        self.inner.put(bytes).attachment(attachment).await.map_err(zenoh_err("publishing", &self.key))?;
        self.stats.count_published();
        Ok(())
    }

    /// The key it publishes on.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// True if at least one subscriber matches this publisher now.
    pub async fn has_subscribers(&self) -> bool {
        self.inner.matching_status().await.map(|s| s.matching()).unwrap_or(false)
    }
}

#[derive(Debug)]
enum Handler {
    Ring(zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>),
    Fifo(zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>),
}

impl Handler {
    async fn recv(&self) -> Option<Sample> {
        match self {
            Handler::Ring(s) => s.handler().recv_async().await.ok(),
            Handler::Fifo(s) => s.handler().recv_async().await.ok(),
        }
    }
}

/// A message as it arrived: the decoded value, the key it came on, when it came.
#[derive(Debug, Clone)]
pub struct Received<M> {
    /// The decoded message.
    pub msg: M,
    /// The key it was published on.
    pub key: String,
    /// When the sample reached this process.
    pub arrived: Instant,
    /// rmw_zenoh's attachment (ROS 2's layout): the publisher's GID, sequence number and
    /// source time.
    pub attachment: Option<Attachment>,
}

/// A subscriber that yields decoded messages and counts (and logs) payloads that do not decode.
#[derive(Debug)]
pub struct Subscriber<M> {
    inner: Handler,
    key: String,
    stats: Arc<NodeStats>,
    /// The ROS 2 subscription (ROS 2's layout), whose samples must carry an attachment.
    entity: Option<Entity>,
    _msg: PhantomData<fn() -> M>,
}

impl<M: Message> Subscriber<M> {
    /// The next message that decodes; `None` once the session is closed.
    ///
    /// A payload that does not decode is logged with its key and the reason, counted in the
    /// node's status, and skipped: bad input never ends the subscription.
    pub async fn recv(&self) -> Option<Received<M>> {
        loop {
            let sample = self.inner.recv().await?;
            let arrived = Instant::now();
            if sample.kind() == SampleKind::Delete {
                continue;
            }
            let key = sample.key_expr().as_str().to_owned();
            let attachment = match (&self.entity, sample.attachment()) {
                (None, _) => None,
                (Some(_), Some(bytes)) => match Attachment::decode(&bytes.to_bytes()) {
                    Ok(a) => Some(a),
                    Err(e) => {
                        self.stats.count_decode_error(&key, format!("'{key}': {e}"));
                        continue;
                    }
                },
                // rmw_zenoh's subscriptions drop such samples too: say why here.
                (Some(_), None) => {
                    self.stats.count_decode_error(&key, format!("'{key}': sample without rmw_zenoh's attachment"));
                    continue;
                }
            };
            let bytes = sample.payload().to_bytes();
            match decode::<M>(&bytes) {
                Ok(msg) => {
                    self.stats.count_received();
                    return Some(Received { msg, key, arrived, attachment });
                }
                Err(e) => {
                    let reason =
                        format!("'{key}': payload of {} bytes is not a {}: {e}", bytes.len(), M::DEFINITION.name);
                    self.stats.count_decode_error(&key, reason);
                }
            }
        }
    }

    /// The key expression subscribed to.
    pub fn key(&self) -> &str {
        &self.key
    }
}
