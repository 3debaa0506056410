//! The bilateral teleoperation loop, closed (issue 7; the systems of Fig. 2.6, 2.9, 2.13 and
//! 2.15, which the thesis draws but evaluates open-loop): the operator side codes position and
//! velocity, the network carries packets ([`crate::packet`]), the teleoperator side recovers
//! the command (eq. 2.7), follows it under a position controller, touches the simulator's
//! material and codes the force it measures back.
//!
//! - [`stream`]: one direction on the wire (any flag codec, the packet, the defensive receiver);
//! - [`sides`]: the OP and the TOP, one tick at a time;
//! - [`closed_loop`]: both in simulated time through the channel emulator ([`crate::channel`]);
//! - [`udp`]: both as two processes exchanging real datagrams at 1 kHz; [`tail`], the
//!   histogram of their per-tick timing, and [`realtime`], the scheduling they can ask for;
//! - [`tdpa`]: the time-domain passivity observers and controllers of the two sides;
//! - [`sessions`]: many independent streams in one process, across cores.

pub mod closed_loop;
pub mod realtime;
pub mod sessions;
pub mod sides;
pub mod stream;
pub mod tail;
pub mod tdpa;
pub mod udp;

pub use closed_loop::{nominal_lag, run_loop, run_uncoded, LoopConfig, LoopMetrics, LoopRun, LoopStats};
pub use sides::{Hand, OperatorSide, Slave, TeleoperatorSide};
pub use stream::{StreamCodec, DOF};
pub use tdpa::{Passivity, TdpaConfig};
