//! Checkpoint and restart: the complete dynamic state as bytes, and back.

use super::{Counters, History, Load, PairOut, Simulation, WALL_SLOTS};
use crate::error::SimError;
use crate::math::V3;

/// Little-endian writer/reader of the checkpoint format.
struct Ck {
    b: Vec<u8>,
    pos: usize,
}

impl Ck {
    fn u(&mut self, v: u64) {
        self.b.extend_from_slice(&v.to_le_bytes());
    }
    fn f(&mut self, v: f64) {
        self.b.extend_from_slice(&v.to_le_bytes());
    }
    fn v3s(&mut self, v: &[V3]) {
        self.u(v.len() as u64);
        for x in v {
            for c in x {
                self.f(*c);
            }
        }
    }
    fn fs(&mut self, v: &[f64]) {
        self.u(v.len() as u64);
        for x in v {
            self.f(*x);
        }
    }
    fn us(&mut self, v: impl ExactSizeIterator<Item = u64>) {
        self.u(v.len() as u64);
        for x in v {
            self.u(x);
        }
    }
    fn take_u(&mut self) -> Result<u64, SimError> {
        let e = self.pos + 8;
        let s = self
            .b
            .get(self.pos..e)
            .ok_or_else(|| SimError::Config("checkpoint truncated".into()))?;
        self.pos = e;
        let mut a = [0u8; 8];
        a.copy_from_slice(s);
        Ok(u64::from_le_bytes(a))
    }
    fn take_f(&mut self) -> Result<f64, SimError> {
        Ok(f64::from_bits(self.take_u()?))
    }
    fn take_len(&mut self, max: usize) -> Result<usize, SimError> {
        let n = self.take_u()? as usize;
        if n > max {
            return Err(SimError::Config(format!(
                "checkpoint: array of {n} exceeds {max}"
            )));
        }
        Ok(n)
    }
    fn take_v3s(&mut self, max: usize) -> Result<Vec<V3>, SimError> {
        let n = self.take_len(max)?;
        (0..n)
            .map(|_| Ok([self.take_f()?, self.take_f()?, self.take_f()?]))
            .collect()
    }
    fn take_fs(&mut self, max: usize) -> Result<Vec<f64>, SimError> {
        let n = self.take_len(max)?;
        (0..n).map(|_| self.take_f()).collect()
    }
    fn take_us(&mut self, max: usize) -> Result<Vec<u64>, SimError> {
        let n = self.take_len(max)?;
        (0..n).map(|_| self.take_u()).collect()
    }
}

const CHECKPOINT_MAGIC: u64 = 0x3150_4b43_4447_4952; // "RIGDCKP1"

impl Simulation {
    /// The complete dynamic state (particles, contact lists and histories, time) as bytes.
    /// Restore it with [`Simulation::restore_checkpoint`] on a simulation built with the same
    /// configuration, materials and walls; the continuation is bit-identical.
    pub fn checkpoint_bytes(&self) -> Vec<u8> {
        let mut c = Ck {
            b: Vec::new(),
            pos: 0,
        };
        let p = &self.particles;
        c.u(CHECKPOINT_MAGIC);
        c.u(self.walls.len() as u64);
        c.u(self.step);
        c.f(self.time_s);
        c.f(self.dt_s);
        c.us(p.id.iter().copied());
        c.v3s(&p.position);
        c.v3s(&p.velocity);
        c.v3s(&p.omega);
        c.fs(&p.orientation.iter().flatten().copied().collect::<Vec<_>>());
        c.fs(&p.radius);
        c.fs(&p.mass);
        c.us(p.material.iter().map(|&m| m as u64));
        c.us(p.active.iter().map(|&a| a as u64));
        c.v3s(
            &self
                .load
                .iter()
                .flat_map(|l| [l.force, l.torque])
                .collect::<Vec<_>>(),
        );
        c.v3s(&self.omega_hat);
        c.us(self.off.iter().map(|&x| x as u64));
        c.us(self.idx.iter().map(|&x| x as u64));
        c.us(self.on.iter().map(|&x| x as u64));
        c.v3s(
            &self
                .ht
                .iter()
                .zip(&self.hr)
                .flat_map(|(t, r)| [*t, *r])
                .collect::<Vec<_>>(),
        );
        c.v3s(
            &self
                .whist
                .iter()
                .flat_map(|h| [h.tangential_m, h.rolling_nm])
                .collect::<Vec<_>>(),
        );
        c.us(self.won.iter().map(|&x| x as u64));
        c.us(self.wmask.iter().copied());
        c.v3s(&self.x_at_build);
        c.u(self.counters.rebuilds);
        c.u(self.counters.removed);
        c.f(self.counters.removed_mass_kg);
        c.u(self.need_rebuild as u64);
        c.b
    }

    /// Replace the dynamic state with a checkpoint written by [`Simulation::checkpoint_bytes`].
    pub fn restore_checkpoint(&mut self, bytes: &[u8]) -> Result<(), SimError> {
        let mut c = Ck {
            b: bytes.to_vec(),
            pos: 0,
        };
        if c.take_u()? != CHECKPOINT_MAGIC {
            return Err(SimError::Config("not a rigd checkpoint (bad magic)".into()));
        }
        if c.take_u()? as usize != self.walls.len() {
            return Err(SimError::Config(
                "checkpoint was written with a different number of walls".into(),
            ));
        }
        let max = bytes.len() / 8;
        let step = c.take_u()?;
        let time_s = c.take_f()?;
        let dt = c.take_f()?;
        if dt != self.dt_s {
            return Err(SimError::Config(format!(
                "checkpoint time step {dt:e} s differs from this simulation's {:e} s",
                self.dt_s
            )));
        }
        let id = c.take_us(max)?;
        let n = id.len();
        let position = c.take_v3s(max)?;
        let velocity = c.take_v3s(max)?;
        let omega = c.take_v3s(max)?;
        let q = c.take_fs(max)?;
        let radius = c.take_fs(max)?;
        let mass = c.take_fs(max)?;
        let material = c.take_us(max)?;
        let active = c.take_us(max)?;
        let load = c.take_v3s(max)?;
        let omega_hat = c.take_v3s(max)?;
        let off = c.take_us(max)?;
        let idx = c.take_us(max)?;
        let on = c.take_us(max)?;
        let hist = c.take_v3s(max)?;
        let whist = c.take_v3s(max)?;
        let won = c.take_us(max)?;
        let wmask = c.take_us(max)?;
        let x_at_build = c.take_v3s(max)?;
        let rebuilds = c.take_u()?;
        let removed = c.take_u()?;
        let removed_mass_kg = c.take_f()?;
        let need_rebuild = c.take_u()? != 0;
        let nw = self.walls.len() * WALL_SLOTS;
        let ok = [
            position.len(),
            velocity.len(),
            omega.len(),
            radius.len(),
            mass.len(),
            material.len(),
            active.len(),
            omega_hat.len(),
            x_at_build.len(),
            wmask.len(),
        ]
        .iter()
        .all(|&l| l == n)
            && q.len() == 4 * n
            && load.len() == 2 * n
            && off.len() == n + 1
            && off.last().copied() == Some(idx.len() as u64)
            && on.len() == idx.len()
            && hist.len() == 2 * idx.len()
            && whist.len() == 2 * n * nw
            && won.len() == n * nw
            && idx.iter().all(|&j| (j as usize) < n)
            && material
                .iter()
                .all(|&m| (m as usize) < self.materials.len());
        if !ok {
            return Err(SimError::Config(
                "checkpoint arrays are inconsistent (corrupt file?)".into(),
            ));
        }
        let p = &mut self.particles;
        p.id = id;
        p.position = position;
        p.velocity = velocity;
        p.omega = omega;
        p.orientation = q.chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
        p.inv_mass = mass.iter().map(|m| 1.0 / m).collect();
        p.inv_inertia = mass
            .iter()
            .zip(&radius)
            .map(|(m, r)| 1.0 / (0.4 * m * r * r))
            .collect();
        p.radius = radius;
        p.mass = mass;
        p.material = material.iter().map(|&m| m as u16).collect();
        p.active = active.iter().map(|&a| a != 0).collect();
        self.load = load
            .chunks(2)
            .map(|c| Load {
                force: c[0],
                torque: c[1],
            })
            .collect();
        self.omega_hat = omega_hat;
        self.off = off.iter().map(|&x| x as u32).collect();
        self.idx = idx.iter().map(|&x| x as u32).collect();
        self.on = on.iter().map(|&x| x != 0).collect();
        self.ht = hist.chunks(2).map(|c| c[0]).collect();
        self.hr = hist.chunks(2).map(|c| c[1]).collect();
        self.pout = vec![PairOut::default(); self.idx.len()];
        self.whist = whist
            .chunks(2)
            .map(|c| History {
                tangential_m: c[0],
                rolling_nm: c[1],
            })
            .collect();
        self.won = won.iter().map(|&x| x != 0).collect();
        self.wmask = wmask;
        self.x_at_build = x_at_build;
        self.step = step;
        self.time_s = time_s;
        self.counters = Counters {
            rebuilds,
            removed,
            removed_mass_kg,
            ..Counters::default()
        };
        self.need_rebuild = need_rebuild;
        for (pose, w) in self.poses.iter_mut().zip(&self.walls) {
            *pose = w.motion.pose(time_s);
        }
        self.max_gap_m = self.jkr_max_gap();
        self.setup_grid();
        self.build_reverse_index();
        self.build_inner();
        Ok(())
    }
}
