//! Two-process ping-pong over iceoryx2, shared by the `ipc-echo` binary and the
//! `ipc_round_trip` bench (included with `#[path]` by both).
//!
//! - `typed`: a [`Measurement`] out, an [`InputPlan`] back, through `controller::runtime::ports`
//!   (exactly the production ports and service settings).
//! - `bare`: a `[f64; 4]` out and back with plain iceoryx2 calls and the same service settings.
//!
//! Either with event wake-ups (the production default) or busy-polling.

#![allow(dead_code)]

use controller::runtime::ports::{
    create_node, EventWaiter, Ipc, LatestPublisher, LatestSubscriber,
};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use shm_types::{InputPlan, Measurement, ServiceNames};
use std::time::Duration;

/// Give up waiting for one answer after this long.
pub const ANSWER_TIMEOUT_NS: u64 = 1_000_000_000;

/// Which payloads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    Typed,
    Bare,
}

/// How to wait.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WakeBy {
    Event,
    Poll,
}

impl Kind {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "typed" => Some(Self::Typed),
            "bare" => Some(Self::Bare),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Typed => "typed",
            Self::Bare => "bare",
        }
    }
}

impl WakeBy {
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "event" => Some(Self::Event),
            "poll" => Some(Self::Poll),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Self::Event => "event",
            Self::Poll => "poll",
        }
    }
}

fn now_ns() -> u64 {
    controller::runtime::clock::monotonic_ns()
}

/// The bare services: `{channel}/ping`, `{channel}/pong` and their events.
struct Bare {
    tx: Publisher<Ipc, [f64; 4], ()>,
    rx: Subscriber<Ipc, [f64; 4], ()>,
    notify: Notifier<Ipc>,
    listen: Listener<Ipc>,
}

fn bare_ports(node: &Node<Ipc>, channel: &str, out: &str, inp: &str) -> Bare {
    let ps = |name: String| {
        node.service_builder(&ServiceName::new(&name).expect("name"))
            .publish_subscribe::<[f64; 4]>()
            .history_size(0)
            .subscriber_max_buffer_size(1)
            .enable_safe_overflow(true)
            .open_or_create()
            .expect("pub-sub service")
    };
    let ev = |name: String| {
        node.service_builder(&ServiceName::new(&name).expect("name"))
            .event()
            .open_or_create()
            .expect("event service")
    };
    Bare {
        tx: ps(format!("{channel}/{out}"))
            .publisher_builder()
            .create()
            .expect("publisher"),
        rx: ps(format!("{channel}/{inp}"))
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .expect("subscriber"),
        notify: ev(format!("{channel}/{out}/event"))
            .notifier_builder()
            .create()
            .expect("notifier"),
        listen: ev(format!("{channel}/{inp}/event"))
            .listener_builder()
            .create()
            .expect("listener"),
    }
}

impl Bare {
    fn send(&self, v: [f64; 4], wake: WakeBy) {
        let _ = self.tx.send_copy(v);
        if wake == WakeBy::Event {
            let _ = self.notify.notify();
        }
    }

    fn receive(&self, wake: WakeBy, timeout_ns: u64) -> Option<[f64; 4]> {
        let t0 = now_ns();
        loop {
            if let Ok(Some(s)) = self.rx.receive() {
                return Some(*s.payload());
            }
            if now_ns() - t0 > timeout_ns {
                return None;
            }
            match wake {
                WakeBy::Event => {
                    let _ = self
                        .listen
                        .timed_wait(|_| {}, Duration::from_nanos(timeout_ns));
                }
                WakeBy::Poll => std::hint::spin_loop(),
            }
        }
    }
}

/// The typed ports of one side.
struct TypedPing {
    tx: LatestPublisher<Measurement>,
    rx: LatestSubscriber<InputPlan>,
    wait: EventWaiter,
}

struct TypedEcho {
    tx: LatestPublisher<InputPlan>,
    rx: LatestSubscriber<Measurement>,
    wait: EventWaiter,
}

/// The measuring side.
pub struct Pinger {
    wake: WakeBy,
    typed: Option<TypedPing>,
    bare: Option<Bare>,
    seq: u64,
    _node: Node<Ipc>,
}

impl Pinger {
    pub fn new(kind: Kind, wake: WakeBy, channel: &str) -> Self {
        let node = create_node("ipc-ping").expect("node");
        let names = ServiceNames::new(channel).expect("channel");
        let (typed, bare) = match kind {
            Kind::Typed => (
                Some(TypedPing {
                    tx: LatestPublisher::create(&node, &names.state).expect("state publisher"),
                    rx: LatestSubscriber::create(&node, &names.command)
                        .expect("command subscriber"),
                    wait: EventWaiter::create(&node, names.command.event_name()).expect("listener"),
                }),
                None,
            ),
            Kind::Bare => (None, Some(bare_ports(&node, channel, "ping", "pong"))),
        };
        Self {
            wake,
            typed,
            bare,
            seq: 0,
            _node: node,
        }
    }

    /// One round trip; returns its duration in ns, `None` if no answer came in time.
    pub fn round_trip(&mut self) -> Option<u64> {
        self.seq += 1;
        let seq = self.seq;
        let t0 = now_ns();
        if let Some(t) = &mut self.typed {
            let mut s = Measurement {
                seq,
                timestamp_ns: t0,
                run_id: 1,
                ..Default::default()
            };
            s.x[0] = 1.0;
            t.tx.send(&s);
            loop {
                if let Some(c) = t.rx.take_latest() {
                    if c.answers_state_seq == seq {
                        return Some(now_ns() - t0);
                    }
                }
                if now_ns() - t0 > ANSWER_TIMEOUT_NS {
                    return None;
                }
                match self.wake {
                    WakeBy::Event => {
                        t.wait.wait_ns(ANSWER_TIMEOUT_NS);
                    }
                    WakeBy::Poll => std::hint::spin_loop(),
                }
            }
        }
        let b = self.bare.as_ref()?;
        b.send([seq as f64, 0.0, 1.0, 2.0], self.wake);
        loop {
            let v = b.receive(self.wake, ANSWER_TIMEOUT_NS)?;
            if v[0] == seq as f64 {
                return Some(now_ns() - t0);
            }
        }
    }

    /// Pings until the echo answers (it may still be starting).
    pub fn wait_for_echo(&mut self, timeout: Duration) -> bool {
        let t0 = std::time::Instant::now();
        while t0.elapsed() < timeout {
            // A short per-ping timeout while the echo is not there yet.
            if self.round_trip_with_timeout(20_000_000).is_some() {
                return true;
            }
        }
        false
    }

    fn round_trip_with_timeout(&mut self, timeout_ns: u64) -> Option<u64> {
        self.seq += 1;
        let seq = self.seq;
        let t0 = now_ns();
        if let Some(t) = &mut self.typed {
            t.tx.send(&Measurement {
                seq,
                timestamp_ns: t0,
                run_id: 1,
                ..Default::default()
            });
            while now_ns() - t0 < timeout_ns {
                if let Some(c) = t.rx.take_latest() {
                    if c.answers_state_seq == seq {
                        return Some(now_ns() - t0);
                    }
                }
                std::thread::sleep(Duration::from_micros(200));
            }
            return None;
        }
        let b = self.bare.as_ref()?;
        b.send([seq as f64, 0.0, 0.0, 0.0], self.wake);
        while now_ns() - t0 < timeout_ns {
            if let Ok(Some(s)) = b.rx.receive() {
                if s.payload()[0] == seq as f64 {
                    return Some(now_ns() - t0);
                }
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        None
    }
}

/// The echoing side: answers every ping until the shutdown flag is set.
pub fn echo(kind: Kind, wake: WakeBy, channel: &str) {
    use controller::runtime::signal::shutdown_requested;
    let node = create_node("ipc-echo").expect("node");
    let names = ServiceNames::new(channel).expect("channel");
    match kind {
        Kind::Typed => {
            let mut e = TypedEcho {
                tx: LatestPublisher::create(&node, &names.command).expect("command publisher"),
                rx: LatestSubscriber::create(&node, &names.state).expect("state subscriber"),
                wait: EventWaiter::create(&node, names.state.event_name()).expect("listener"),
            };
            let mut cmd = InputPlan {
                n_knots: 21,
                knot_spacing: 0.1,
                run_id: 2,
                ..Default::default()
            };
            while !shutdown_requested() {
                match e.rx.take_latest() {
                    Some(s) => {
                        cmd.seq += 1;
                        cmd.answers_state_seq = s.seq;
                        cmd.plan_start = s.plant_time;
                        e.tx.send(&cmd);
                    }
                    None => match wake {
                        WakeBy::Event => {
                            e.wait.wait_ns(100_000_000);
                        }
                        WakeBy::Poll => std::hint::spin_loop(),
                    },
                }
            }
        }
        Kind::Bare => {
            let b = bare_ports(&node, channel, "pong", "ping");
            while !shutdown_requested() {
                if let Some(v) = b.receive(wake, 100_000_000) {
                    b.send(v, wake);
                }
            }
        }
    }
}
