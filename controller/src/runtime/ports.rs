//! iceoryx2 services and ports with latest-value semantics, and event wake-ups.
//!
//! Every publish-subscribe service here is opened with `history_size(0)`,
//! `subscriber_max_buffer_size(1)` and `enable_safe_overflow(true)`: a publisher never blocks,
//! the newest sample overwrites an unread one, and a subscriber always sees the latest value.
//! After each sample the publisher notifies an event service; the receiver waits on the
//! listener's file descriptor with `ppoll`, which a signal interrupts and whose timeout is in
//! nanoseconds (not rounded to milliseconds like `WaitSet` timeouts).

use super::clock::timespec_from_ns;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut_uninit::SampleMutUninit;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::port_factory::{event, publish_subscribe};
use shm_types::{Topic, MAX_LISTENERS, MAX_NODES, MAX_NOTIFIERS, MAX_PUBLISHERS, MAX_SUBSCRIBERS};
use std::fmt::Debug;
use std::mem::MaybeUninit;

/// The service type used everywhere: inter-process, single-threaded ports.
pub type Ipc = ipc::Service;

/// A start-up error from iceoryx2, with what was being done. `bad_input` is set when the
/// problem is the user's to fix, exit code 2: the service exists with another payload type or
/// settings (another version of the program holds it), or the channel already has a live
/// process in the role this one wants ([`LatestPublisher::create_sole`]).
#[derive(Debug)]
pub struct PortError {
    /// What failed, with iceoryx2's reason.
    pub message: String,
    /// A problem of the input (exit code 2), not of the system.
    pub bad_input: bool,
}

impl std::fmt::Display for PortError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for PortError {}

fn port_error(what: impl std::fmt::Display, e: impl Debug) -> PortError {
    PortError {
        message: format!("{what}: {e:?}"),
        bad_input: false,
    }
}

/// A failure to open a service: one that exists with another payload type or settings is the
/// user's to fix (another build of the programs holds the channel), with a hint.
fn service_error(what: impl std::fmt::Display, e: impl Debug, incompatible: bool) -> PortError {
    let mut err = port_error(what, e);
    if incompatible {
        err.message.push_str(
            " (the service exists with another payload type version or settings: is another \
             build of plant-sim / controller running on this channel?)",
        );
        err.bad_input = true;
    }
    err
}

/// Whether a publish-subscribe service exists with another type or settings than ours.
fn incompatible_topic(e: &PublishSubscribeOpenOrCreateError) -> bool {
    use PublishSubscribeOpenError as E;
    matches!(
        e,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            E::IncompatibleTypes
                | E::IncompatibleMessagingPattern
                | E::IncompatibleAttributes
                | E::IncompatibleOverflowBehavior
                | E::DoesNotSupportRequestedMinBufferSize
                | E::DoesNotSupportRequestedMinHistorySize
                | E::DoesNotSupportRequestedMinSubscriberBorrowedSamples
                | E::DoesNotSupportRequestedAmountOfPublishers
                | E::DoesNotSupportRequestedAmountOfSubscribers
                | E::DoesNotSupportRequestedAmountOfNodes
        )
    )
}

/// Whether an event service exists with other settings than ours.
fn incompatible_event(e: &EventOpenOrCreateError) -> bool {
    use EventOpenError as E;
    matches!(
        e,
        EventOpenOrCreateError::EventOpenError(
            E::IncompatibleMessagingPattern
                | E::IncompatibleAttributes
                | E::IncompatibleDeadline
                | E::IncompatibleNotifierCreatedEvent
                | E::IncompatibleNotifierDroppedEvent
                | E::IncompatibleNotifierDeadEvent
                | E::DoesNotSupportRequestedAmountOfNotifiers
                | E::DoesNotSupportRequestedAmountOfListeners
                | E::DoesNotSupportRequestedMaxEventId
                | E::DoesNotSupportRequestedAmountOfNodes
        )
    )
}

/// Creates this process's iceoryx2 node, with iceoryx2's own signal handling disabled (see
/// [`super::signal`]). Node creation also cleans up resources of dead nodes: do it at start-up,
/// never inside a cycle.
pub fn create_node(name: &str) -> Result<Node<Ipc>, PortError> {
    // iceoryx2 warns on stderr that no config file exists; keep its log to errors unless the
    // user asks for more with IOX2_LOG_LEVEL.
    set_log_level_from_env_or(LogLevel::Error);
    let node_name =
        NodeName::new(name).map_err(|e| port_error(format!("node name {name:?}"), e))?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Ipc>()
        .map_err(|e| {
            let mut err = port_error("creating the iceoryx2 node", e);
            err.message.push_str(&not_ours_hint());
            err
        })
}

/// Why node creation fails for a user other than the one whose iceoryx2 directory exists:
/// iceoryx2 creates its files for their owner only (its directory `rwxr-x---`), and reports
/// only an internal error. Empty when the directory is this user's (or missing).
fn not_ours_hint() -> String {
    use std::os::unix::fs::MetadataExt;
    let root = Config::global_config().global.root_path().to_string();
    let Ok(m) = std::fs::metadata(&root) else {
        return String::new();
    };
    // SAFETY: geteuid has no preconditions.
    let me = unsafe { libc::geteuid() };
    if m.uid() == me {
        return String::new();
    }
    format!(
        " (permission denied: the iceoryx2 directory {root} belongs to user id {} with mode \
         {:o}, and iceoryx2 gives its files and shared memory to their owner only; run as that \
         user)",
        m.uid(),
        m.mode() & 0o7777
    )
}

fn service_name(name: &str) -> Result<ServiceName, PortError> {
    ServiceName::new(name).map_err(|e| port_error(format!("service name {name:?}"), e))
}

/// Opens (or creates) the latest-value publish-subscribe service of `topic`.
pub fn latest_value_service<T: ZeroCopySend + Debug + Copy + 'static>(
    node: &Node<Ipc>,
    topic: &Topic<T>,
) -> Result<publish_subscribe::PortFactory<Ipc, T, ()>, PortError> {
    let name = topic.name.as_str();
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| {
            let incompatible = incompatible_topic(&e);
            service_error(format!("opening service {name}"), e, incompatible)
        })
}

/// Opens the existing publish-subscribe service `name` as if it carried payload `T`: what a
/// stray process of another build does. `Ok(true)` if iceoryx2 refused it as incompatible (the
/// payload type or settings differ), `Ok(false)` if it opened; any other failure is an error.
pub fn refuses_payload<T: ZeroCopySend + Debug + Copy + 'static>(
    node: &Node<Ipc>,
    name: &str,
) -> Result<bool, PortError> {
    let opened = node
        .service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(1)
        .enable_safe_overflow(true)
        .open();
    match opened {
        Ok(_) => Ok(false),
        Err(e) => {
            let wrapped = PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(e);
            if incompatible_topic(&wrapped) {
                Ok(true)
            } else {
                Err(port_error(format!("opening service {name}"), wrapped))
            }
        }
    }
}

/// Tries to add a publisher to `topic` beside its owner: what a stray process does. `Ok(true)`
/// if refused for the publisher limit ([`MAX_PUBLISHERS`]); `Ok(false)` if it was created (and
/// at once dropped: the service had no live publisher).
pub fn refuses_publisher<T: ZeroCopySend + Debug + Copy + 'static>(
    node: &Node<Ipc>,
    topic: &Topic<T>,
) -> Result<bool, PortError> {
    match latest_value_service(node, topic)?
        .publisher_builder()
        .create()
    {
        Ok(_) => Ok(false),
        Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => Ok(true),
        Err(e) => Err(port_error(
            format!("creating a publisher on {}", topic.name),
            e,
        )),
    }
}

/// Opens (or creates) an event service.
pub fn event_service(node: &Node<Ipc>, name: &str) -> Result<event::PortFactory<Ipc>, PortError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(MAX_NOTIFIERS)
        .max_listeners(MAX_LISTENERS)
        .max_nodes(MAX_NODES)
        .open_or_create()
        .map_err(|e| {
            let incompatible = incompatible_event(&e);
            service_error(format!("opening event service {name}"), e, incompatible)
        })
}

/// How long [`LatestPublisher::create_sole`] waits for another process's cleanup of a dead
/// node (about 3 ms here); start-up only.
const DEAD_NODE_CLEANUP_WAIT: std::time::Duration = std::time::Duration::from_secs(1);

/// The channel prefix of a service name (`C/state` -> `C`).
fn channel_of(service: &str) -> &str {
    service.rsplit_once('/').map_or(service, |(c, _)| c)
}

/// The live process that publishes on `topic` (the plant on `C/state`, the controller on
/// `C/command`), described for a message, if there is one. Dead publishers (SIGKILLed
/// processes) are removed first. For launchers that must not start a process into a channel
/// that is taken.
pub fn live_writer<T: ZeroCopySend + Debug + Copy + 'static>(
    node: &Node<Ipc>,
    topic: &Topic<T>,
) -> Result<Option<String>, PortError> {
    let service = latest_value_service(node, topic)?;
    service.blocking_cleanup_dead_nodes(DEAD_NODE_CLEANUP_WAIT);
    Ok(live_publisher(&service))
}

/// The error for a channel whose `name` already has a live writer `owner` in `role`: a problem
/// of the input (exit code 2), named for the user.
pub fn channel_taken(role: &str, name: &str, owner: &str) -> PortError {
    PortError {
        message: format!(
            "channel {:?} already has a {role}: {owner} publishes on {name}; a second {role} \
             would collide with it (stop it, or give this one another --channel)",
            channel_of(name)
        ),
        bad_input: true,
    }
}

/// The live process that publishes on `service`, described by its pid, executable and node
/// name, if there is one. A node of another user (whose liveness cannot be read) counts as live.
fn live_publisher<T: ZeroCopySend + Debug + Copy + 'static>(
    service: &publish_subscribe::PortFactory<Ipc, T, ()>,
) -> Option<String> {
    let mut publishers = Vec::new();
    service.dynamic_config().list_publishers(|p| {
        publishers.push(p.node_id);
        CallbackProgression::Continue
    });
    let mut owner = None;
    let _ = service.nodes(|state| {
        if !publishers.contains(state.node_id()) {
            return CallbackProgression::Continue;
        }
        owner = match &state {
            NodeState::Alive(view) => Some(match view.details() {
                Some(d) => format!(
                    "process {} ({}, iceoryx2 node {:?})",
                    d.process_id().value(),
                    d.executable(),
                    d.name().as_str()
                ),
                None => format!("iceoryx2 node {}", view.id()),
            }),
            NodeState::Inaccessible(id) => Some(format!("iceoryx2 node {id} of another user")),
            NodeState::Dead(_) | NodeState::Undefined(_) => None,
        };
        if owner.is_some() {
            CallbackProgression::Stop
        } else {
            CallbackProgression::Continue
        }
    });
    owner
}

/// A shared-memory sample loaned from a publisher and not yet written.
type Loan<T> = SampleMutUninit<Ipc, MaybeUninit<T>, ()>;

/// A publisher plus the notifier of its event service.
///
/// Publishing has three steps that a real-time loop can place apart: [`Self::publish`] writes
/// the value into a shared-memory sample and sends it (from then on the subscribers see it),
/// [`Self::notify`] wakes the listeners of the event service (a system call; waking a sleeping
/// process on another CPU costs tens of microseconds on a virtual machine), and
/// [`Self::prepare`] loans the sample the next [`Self::publish`] writes to, so that the loan
/// (iceoryx2 allocates a small `Rc` per loan) happens outside the timed part of a cycle.
/// [`Self::send`] does publish and notify in one.
pub struct LatestPublisher<T: ZeroCopySend + Debug + Copy + 'static> {
    // Declared before the publisher: a loaned sample goes back before its port is dropped.
    loaned: Option<Loan<T>>,
    publisher: Publisher<Ipc, T, ()>,
    notifier: Option<Notifier<Ipc>>,
    service: publish_subscribe::PortFactory<Ipc, T, ()>,
    /// Failed loans or sends.
    pub send_errors: u64,
    /// Failed notifications.
    pub notify_errors: u64,
}

impl<T: ZeroCopySend + Debug + Copy + 'static> LatestPublisher<T> {
    /// Creates the ports of `topic` (with a notifier of its event service, if it has one).
    pub fn create(node: &Node<Ipc>, topic: &Topic<T>) -> Result<Self, PortError> {
        let service = latest_value_service(node, topic)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| port_error(format!("creating a publisher on {}", topic.name), e))?;
        Self::with_publisher(node, service, publisher, topic.event.as_deref())
    }

    /// Creates the ports as the one writer of `name`, for `role` (what the process is, for the
    /// message): refuses with a [`PortError`] that names the live owner (`bad_input`, exit 2)
    /// when a live process already publishes there, and leaves that owner undisturbed (no port
    /// of ours is created). A dead owner's publisher (a SIGKILLed process) is removed first,
    /// so a restarted process takes the channel over.
    ///
    /// Every service has room for one publisher ([`MAX_PUBLISHERS`]), so two processes that
    /// start at the same instant cannot both get it: the loser's creation fails, and is
    /// reported the same way.
    pub fn create_sole(node: &Node<Ipc>, topic: &Topic<T>, role: &str) -> Result<Self, PortError> {
        let name = topic.name.as_str();
        let service = latest_value_service(node, topic)?;
        // Node creation already removed every dead node; this waits for a cleanup that another
        // process may be running on this service right now.
        service.blocking_cleanup_dead_nodes(DEAD_NODE_CLEANUP_WAIT);
        let taken = |owner: String| channel_taken(role, name, &owner);
        if let Some(owner) = live_publisher(&service) {
            return Err(taken(owner));
        }
        let publisher = match service.publisher_builder().create() {
            Ok(p) => p,
            Err(PublisherCreateError::ExceedsMaxSupportedPublishers) => {
                return Err(taken(live_publisher(&service).unwrap_or_else(|| {
                    "a process that died and whose resources could not be removed".into()
                })))
            }
            Err(e) => return Err(port_error(format!("creating a publisher on {name}"), e)),
        };
        Self::with_publisher(node, service, publisher, topic.event.as_deref())
    }

    fn with_publisher(
        node: &Node<Ipc>,
        service: publish_subscribe::PortFactory<Ipc, T, ()>,
        publisher: Publisher<Ipc, T, ()>,
        event: Option<&str>,
    ) -> Result<Self, PortError> {
        let notifier = match event {
            Some(ev) => Some(
                event_service(node, ev)?
                    .notifier_builder()
                    .create()
                    .map_err(|e| port_error(format!("creating a notifier on {ev}"), e))?,
            ),
            None => None,
        };
        Ok(Self {
            loaned: None,
            publisher,
            notifier,
            service,
            send_errors: 0,
            notify_errors: 0,
        })
    }

    /// Writes `value` into a shared-memory sample (the one [`Self::prepare`] loaned, else a
    /// new loan) and sends it: the subscribers see it from now on. Does not notify. Never
    /// blocks; failures are counted and reported as `false`.
    #[inline]
    pub fn publish(&mut self, value: &T) -> bool {
        let loan = match self.loaned.take() {
            Some(sample) => Ok(sample),
            None => self.publisher.loan_uninit(),
        };
        let ok = match loan {
            Ok(mut sample) => {
                // One copy, straight into shared memory.
                sample.payload_mut().write(*value);
                // SAFETY: the payload was written just above.
                unsafe { sample.assume_init() }.send().is_ok()
            }
            Err(_) => false,
        };
        if !ok {
            self.send_errors += 1;
        }
        ok
    }

    /// Notifies the listeners of the event service, if there is one (a system call that
    /// wakes them). Never blocks; a failure is counted and reported as `false`.
    #[inline]
    pub fn notify(&mut self) -> bool {
        let ok = self.notifier.as_ref().is_none_or(|n| n.notify().is_ok());
        if !ok {
            self.notify_errors += 1;
        }
        ok
    }

    /// Loans the sample that the next [`Self::publish`] writes to, if none is loaned yet, so
    /// that the loan is not on the publication's path. A failed loan is left to
    /// [`Self::publish`] to retry and count.
    #[inline]
    pub fn prepare(&mut self) {
        if self.loaned.is_none() {
            self.loaned = self.publisher.loan_uninit().ok();
        }
    }

    /// [`Self::publish`], then [`Self::notify`]: returns whether the value was sent.
    #[inline]
    pub fn send(&mut self, value: &T) -> bool {
        let ok = self.publish(value);
        self.notify();
        ok
    }

    /// Subscribers currently connected (including dead ones not yet cleaned up).
    pub fn subscriber_count(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

/// A subscriber that hands out the newest sample, by value.
pub struct LatestSubscriber<T: ZeroCopySend + Debug + Copy + 'static> {
    subscriber: Subscriber<Ipc, T, ()>,
    service: publish_subscribe::PortFactory<Ipc, T, ()>,
    /// Failed receives.
    pub receive_errors: u64,
}

impl<T: ZeroCopySend + Debug + Copy + 'static> LatestSubscriber<T> {
    /// Creates the subscriber of `topic` (buffer of one sample).
    pub fn create(node: &Node<Ipc>, topic: &Topic<T>) -> Result<Self, PortError> {
        let service = latest_value_service(node, topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(|e| port_error(format!("creating a subscriber on {}", topic.name), e))?;
        Ok(Self {
            subscriber,
            service,
            receive_errors: 0,
        })
    }

    /// Drains the subscriber and returns the newest sample, if any arrived. Never blocks.
    #[inline]
    pub fn take_latest(&mut self) -> Option<T> {
        let mut latest = None;
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => latest = Some(*sample.payload()),
                Ok(None) => break,
                Err(_) => {
                    self.receive_errors += 1;
                    break;
                }
            }
        }
        latest
    }

    /// Publishers currently connected (including dead ones not yet cleaned up).
    pub fn publisher_count(&self) -> usize {
        self.service.dynamic_config().number_of_publishers()
    }
}

/// How [`EventWaiter::wait_ns`] ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// At least one notification arrived.
    Notified,
    /// The timeout passed.
    Timeout,
    /// A signal interrupted the wait.
    Interrupted,
    /// `ppoll` failed.
    Error,
}

/// A listener on an event service, waited on with `ppoll`.
pub struct EventWaiter {
    listener: Listener<Ipc>,
    fd: i32,
}

impl EventWaiter {
    /// Creates a listener on the event service `name`.
    pub fn create(node: &Node<Ipc>, name: &str) -> Result<Self, PortError> {
        let listener = event_service(node, name)?
            .listener_builder()
            .create()
            .map_err(|e| port_error(format!("creating a listener on {name}"), e))?;
        // SAFETY: the descriptor stays owned by the listener, which lives as long as `self`.
        let fd = unsafe { listener.file_descriptor().native_handle() };
        Ok(Self { listener, fd })
    }

    /// Waits up to `timeout_ns` for a notification, then consumes all pending ones.
    #[inline]
    pub fn wait_ns(&self, timeout_ns: u64) -> Wake {
        let mut pfd = libc::pollfd {
            fd: self.fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let ts = timespec_from_ns(timeout_ns);
        // SAFETY: one valid pollfd, a valid timespec, no signal mask change.
        let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        match rc {
            0 => Wake::Timeout,
            n if n > 0 => {
                self.drain();
                Wake::Notified
            }
            _ => {
                if std::io::Error::last_os_error().raw_os_error() == Some(libc::EINTR) {
                    Wake::Interrupted
                } else {
                    Wake::Error
                }
            }
        }
    }

    /// Consumes pending notifications without waiting.
    #[inline]
    pub fn drain(&self) {
        let _ = self.listener.try_wait(|_| {});
    }
}
