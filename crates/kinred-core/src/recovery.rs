//! Velocity-assisted position recovery, eq. 2.7: between packets the receiver moves the last
//! received position along the last received velocity, x′(i+m) = x̃(i) + ẋ̃(i)·m·Ts, and holds
//! the velocity; force is simply held (eq. 2.8, the ZOH of [`crate::predict::zoh`]).

use crate::samples::{check_dof, check_sample};
use crate::{Error, Result};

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
}
