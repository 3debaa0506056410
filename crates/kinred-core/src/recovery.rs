//! Velocity-assisted position recovery, eq. 2.7: between packets the receiver moves the last
//! received position along the last received velocity, x′(i+m) = x̃(i) + ẋ̃(i)·m·Ts, and holds
//! the velocity; force is simply held (eq. 2.8, the ZOH of [`crate::predict::zoh`]).

use crate::samples::{check_dof, check_sample};
use crate::state::{StateReader, StateWriter};
use crate::{Error, Result};

/// The kind and version of a [`PositionRecovery`]'s state record ([`crate::state`]).
pub const RECOVERY_STATE: (&str, u16) = ("PositionRecovery", 1);

/// Receiver state of eq. 2.7.
#[derive(Debug, Clone)]
pub struct PositionRecovery {
    dof: usize,
    ts: f64,
    position: Vec<f64>,
    velocity: Vec<f64>,
    out: Vec<f64>,
    since: u64,
    received: bool,
}

impl PositionRecovery {
    /// `ts` is the sampling interval in seconds (1 ms at 1 kHz). Outputs zeros before a packet.
    pub fn new(dof: usize, ts: f64) -> Result<Self> {
        check_dof(dof)?;
        if !(ts.is_finite() && ts > 0.0) {
            return Err(Error::config("ts", format!("sampling interval must be finite and > 0, got {ts}")));
        }
        Ok(PositionRecovery {
            dof,
            ts,
            position: vec![0.0; dof],
            velocity: vec![0.0; dof],
            out: vec![0.0; dof],
            since: 0,
            received: false,
        })
    }

    /// One tick, checked. Returns (position, velocity) shown to the receiver.
    pub fn decode(&mut self, received: Option<(&[f64], &[f64])>) -> Result<(&[f64], &[f64])> {
        if let Some((x, v)) = received {
            check_sample(x, self.dof, 0)?;
            check_sample(v, self.dof, 0)?;
        }
        Ok(self.decode_unchecked(received))
    }

    #[inline]
    pub fn decode_unchecked(&mut self, received: Option<(&[f64], &[f64])>) -> (&[f64], &[f64]) {
        match received {
            Some((x, v)) => {
                self.position.copy_from_slice(x);
                self.velocity.copy_from_slice(v);
                self.out.copy_from_slice(x);
                self.since = 0;
                self.received = true;
            }
            None if self.received => {
                self.since += 1;
                let h = self.since as f64 * self.ts;
                for ((o, &x), &v) in self.out.iter_mut().zip(&self.position).zip(&self.velocity) {
                    *o = x + v * h;
                }
            }
            None => {}
        }
        (&self.out, &self.velocity)
    }

    pub fn reset(&mut self) {
        self.position.fill(0.0);
        self.velocity.fill(0.0);
        self.out.fill(0.0);
        self.since = 0;
        self.received = false;
    }

    pub fn dof(&self) -> usize {
        self.dof
    }
    /// The sampling interval, s.
    pub fn ts(&self) -> f64 {
        self.ts
    }

    /// The running state as a record ([`crate::state`], [`RECOVERY_STATE`]): the DoF and `ts`
    /// (checked on import), the last received position and velocity, the position shown, the
    /// ticks since that packet and whether one has arrived.
    pub fn export_state(&self) -> Vec<u8> {
        let mut w = StateWriter::new(RECOVERY_STATE.0, RECOVERY_STATE.1);
        w.u64(self.dof as u64);
        w.f64(self.ts);
        w.f64s(&self.position);
        w.f64s(&self.velocity);
        w.f64s(&self.out);
        w.u64(self.since);
        w.bool(self.received);
        w.finish()
    }

    /// Continues from a state [`PositionRecovery::export_state`] wrote for a recovery of this DoF
    /// and `ts`; another record is an [`Error::Config`] on `state`, and this one is unchanged.
    pub fn import_state(&mut self, bytes: &[u8]) -> Result<()> {
        let mut r = StateReader::new(bytes, RECOVERY_STATE.0, &[RECOVERY_STATE.1])?;
        let dof = r.u64("dof")?;
        r.expect("dof", dof, self.dof as u64)?;
        let ts = r.f64("ts")?;
        r.expect("ts", ts, self.ts)?;
        let position = r.f64s("position", self.dof)?;
        let velocity = r.f64s("velocity", self.dof)?;
        let out = r.f64s("out", self.dof)?;
        let (since, received) = (r.u64("since")?, r.bool("received")?);
        r.finish()?;
        (self.position, self.velocity, self.out, self.since, self.received) =
            (position, velocity, out, since, received);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moves_along_held_velocity() {
        let mut r = PositionRecovery::new(2, 0.001).unwrap();
        let (x, _) = r.decode(Some((&[1.0, 2.0], &[10.0, -5.0]))).unwrap();
        assert_eq!(x, &[1.0, 2.0]);
        r.decode(None).unwrap();
        let (x, v) = r.decode(None).unwrap();
        assert!((x[0] - 1.02).abs() < 1e-12 && (x[1] - 1.99).abs() < 1e-12);
        assert_eq!(v, &[10.0, -5.0]);
    }

    #[test]
    fn an_imported_state_continues_as_the_exporting_recovery() {
        use crate::state::assert_refused;
        let mut a = PositionRecovery::new(2, 0.001).unwrap();
        a.decode(Some((&[1.0, 2.0], &[10.0, -5.0]))).unwrap();
        a.decode(None).unwrap();
        let mut b = PositionRecovery::new(2, 0.001).unwrap();
        b.import_state(&a.export_state()).unwrap();
        for i in 0..20 {
            let p = [i as f64 * 0.1, 1.0];
            let got = if i % 7 == 3 { Some((&p[..], &[1.0, 1.0][..])) } else { None };
            let (xa, va) = a.decode(got).unwrap();
            let (xa, va) = (xa.to_vec(), va.to_vec());
            let (xb, vb) = b.decode(got).unwrap();
            assert_eq!((xa.as_slice(), va.as_slice()), (xb, vb));
        }
        assert_refused(PositionRecovery::new(2, 0.002).unwrap().import_state(&a.export_state()), "ts");
        assert_refused(PositionRecovery::new(3, 0.001).unwrap().import_state(&a.export_state()), "dof");
    }
}
