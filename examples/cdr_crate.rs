//! The log's encoders (src/log/cdr.rs) against the hand-written one armrt had first: the fixed-layout
//! messages (the torque command here) go through the serde-based `cdr` crate; the per-tick messages with
//! strings (the joint state here, and `/tf`) are written field by field into a slice, which took a
//! quarter of serde's time for `/tf` (src/log/cdr.rs, `Writer`). This encodes both messages both ways,
//! checks that the bytes are the same, and times them and counts their heap allocations per message.
//!
//!   cargo run --release --example cdr_crate

use armrt::log::format::Logged;
use armrt::protocol::{StateSample, TorqueSample};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

/// Counts every allocation, so a per-message allocation shows as one per encode.
struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

const N: u64 = 1_000_000;

/// ns per call and allocations per call of `f`, over N calls.
fn measure(mut f: impl FnMut(u64)) -> (f64, f64) {
    f(0);
    let allocations = ALLOCATIONS.load(Ordering::Relaxed);
    let began = Instant::now();
    for k in 0..N {
        f(k);
    }
    let ns = began.elapsed().as_nanos() as f64 / N as f64;
    let per = (ALLOCATIONS.load(Ordering::Relaxed) - allocations) as f64 / N as f64;
    (ns, per)
}

fn state(k: u64) -> StateSample {
    StateSample {
        seq: k,
        stamp_ns: 1_000_000_000 + k * 1_000_000,
        sim_time: k as f64 * 1e-3,
        theta: [0.1 + k as f64 * 1e-6, -0.2],
        omega: [0.3, 0.4],
        tau_applied: [5.0, -6.0],
        ..Default::default()
    }
}

fn torque(k: u64) -> TorqueSample {
    TorqueSample {
        seq: k,
        state_stamp_ns: 1_000_000_000 + k * 1_000_000,
        receive_ns: 1_000_010_000 + k * 1_000_000,
        stamp_ns: 1_000_020_000 + k * 1_000_000,
        tau: [1.0, 2.0],
        v: [3.0, 4.0],
        theta_d: [0.7, -0.7],
        count: k,
        states_skipped: 0,
    }
}

fn hand_state(buf: &mut Vec<u8>, s: &StateSample) {
    hand_written::encode_joint_state(buf, s.stamp_ns, &s.theta, &s.omega, &s.tau_applied);
}

/// The hand-written encoder armrt had first (src/cdr.rs until the crate replaced it), as the
/// baseline: it writes through the Vec, whose length the compiler reloads after every byte.
mod hand_written {
    use armrt::protocol::TorqueSample;

    /// CDR encapsulation header: CDR, little endian, no options.
    const ENCAPSULATION_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

    /// Appends CDR-encoded fields to a reusable buffer (alignment is relative to the end of the header).
    pub struct CdrWriter<'a> {
        buf: &'a mut Vec<u8>,
    }

    impl<'a> CdrWriter<'a> {
        pub fn new(buf: &'a mut Vec<u8>) -> Self {
            buf.clear();
            buf.extend_from_slice(&ENCAPSULATION_LE);
            Self { buf }
        }

        fn align(&mut self, n: usize) {
            while !(self.buf.len() - ENCAPSULATION_LE.len()).is_multiple_of(n) {
                self.buf.push(0);
            }
        }

        pub fn u32(&mut self, v: u32) {
            self.align(4);
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        pub fn i32(&mut self, v: i32) {
            self.align(4);
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        pub fn u64(&mut self, v: u64) {
            self.align(8);
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        pub fn f64(&mut self, v: f64) {
            self.align(8);
            self.buf.extend_from_slice(&v.to_le_bytes());
        }
        pub fn f64_array(&mut self, v: &[f64]) {
            for &x in v {
                self.f64(x);
            }
        }
        pub fn f64_seq(&mut self, v: &[f64]) {
            self.u32(v.len() as u32);
            self.f64_array(v);
        }
        pub fn string(&mut self, s: &str) {
            self.u32(s.len() as u32 + 1);
            self.buf.extend_from_slice(s.as_bytes());
            self.buf.push(0);
        }
        pub fn string_seq(&mut self, v: &[&str]) {
            self.u32(v.len() as u32);
            for s in v {
                self.string(s);
            }
        }
    }

    /// Encodes the arm's joint state; `stamp_ns` becomes header.stamp.
    pub fn encode_joint_state(
        buf: &mut Vec<u8>,
        stamp_ns: u64,
        theta: &[f64; 2],
        omega: &[f64; 2],
        effort: &[f64; 2],
    ) {
        let mut w = CdrWriter::new(buf);
        w.i32((stamp_ns / 1_000_000_000) as i32);
        w.u32((stamp_ns % 1_000_000_000) as u32);
        w.string("arm");
        w.string_seq(&armrt::cdr::JOINT_NAMES);
        w.f64_seq(theta);
        w.f64_seq(omega);
        w.f64_seq(effort);
    }

    pub fn encode_torque(buf: &mut Vec<u8>, t: &TorqueSample) {
        let mut w = CdrWriter::new(buf);
        w.u64(t.seq);
        w.u64(t.state_stamp_ns);
        w.u64(t.receive_ns);
        w.u64(t.stamp_ns);
        w.f64_array(&t.tau);
        w.f64_array(&t.v);
        w.f64_array(&t.theta_d);
        w.u64(t.count);
        w.u64(t.states_skipped);
    }
}

fn main() {
    let (mut ours, mut theirs) = (Vec::with_capacity(256), Vec::with_capacity(256));
    for k in [0, 1, 12_345] {
        hand_state(&mut ours, &state(k));
        state(k).encode(&mut theirs);
        assert_eq!(ours, theirs, "JointState bytes differ at tick {k}");
        hand_written::encode_torque(&mut ours, &torque(k));
        torque(k).encode(&mut theirs);
        assert_eq!(ours, theirs, "TorqueCommand bytes differ at tick {k}");
    }
    println!("same bytes from both encoders for JointState and TorqueCommand");
    let rows = [
        (
            "JointState, first hand-written",
            measure(|k| hand_state(&mut ours, &state(k))),
        ),
        (
            "JointState, armrt's slice writer",
            measure(|k| state(k).encode(&mut theirs)),
        ),
        (
            "TorqueCommand, first hand-written",
            measure(|k| hand_written::encode_torque(&mut ours, &torque(k))),
        ),
        (
            "TorqueCommand, cdr crate",
            measure(|k| torque(k).encode(&mut theirs)),
        ),
    ];
    for (name, (ns, allocations)) in rows {
        println!("{name:<34} {ns:6.1} ns/message  {allocations:.2} allocations/message");
    }
}
