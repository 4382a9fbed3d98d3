//! Files: LAMMPS data files (atom_style sphere / LIGGGHTS granular) as initial state, VTK
//! (legacy ASCII polydata, ParaView) particle snapshots, CSV signal tables, and checkpoints.

use std::io::Write;
use std::path::Path;

use crate::engine::{ParticleInit, Simulation};
use crate::error::SimError;
use crate::math::V3;

/// Particles read from a LAMMPS data file.
#[derive(Debug, Clone, PartialEq)]
pub struct LammpsData {
    /// Box lower corner (xlo, ylo, zlo), m.
    pub box_lo: V3,
    /// Box upper corner, m.
    pub box_hi: V3,
    /// Atom ids, in file order.
    pub ids: Vec<u64>,
    /// Atom types (1-based, as in the file).
    pub types: Vec<u32>,
    /// Densities, kg/m³.
    pub densities: Vec<f64>,
    /// Initial states (material = type − 1).
    pub particles: Vec<ParticleInit>,
}

/// Read a LAMMPS data file with atom_style sphere: `id type diameter density x y z [ix iy iz]`,
/// and an optional `Velocities` section `id vx vy vz wx wy wz`.
pub fn read_lammps_data(path: &Path) -> Result<LammpsData, SimError> {
    let text = std::fs::read_to_string(path).map_err(|e| SimError::Io {
        path: path.display().to_string(),
        source: e,
    })?;
    parse_lammps_data(&path.display().to_string(), &text)
}

/// Parse the text of a LAMMPS data file (see [`read_lammps_data`]).
pub fn parse_lammps_data(name: &str, text: &str) -> Result<LammpsData, SimError> {
    let perr = |line: usize, m: String| SimError::Parse {
        path: name.into(),
        line,
        message: m,
    };
    let num = |tok: &str, line: usize| -> Result<f64, SimError> {
        let v: f64 = tok
            .parse()
            .map_err(|_| perr(line, format!("bad number '{tok}'")))?;
        if !v.is_finite() {
            return Err(perr(line, format!("non-finite number '{tok}'")));
        }
        Ok(v)
    };
    let mut natoms: Option<usize> = None;
    let mut lo = [0.0; 3];
    let mut hi = [0.0; 3];
    let mut section = "";
    let mut d = LammpsData {
        box_lo: lo,
        box_hi: hi,
        ids: vec![],
        types: vec![],
        densities: vec![],
        particles: vec![],
    };
    let mut index: std::collections::HashMap<u64, usize> = std::collections::HashMap::new();
    let mut nvel = 0usize;
    for (k, raw) in text.lines().enumerate() {
        let ln = k + 1;
        if k == 0 {
            continue; // title line
        }
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let toks: Vec<&str> = line.split_whitespace().collect();
        if toks[0]
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic())
        {
            section = match toks[0] {
                "Atoms" => "atoms",
                "Velocities" => "vel",
                _ => "skip",
            };
            continue;
        }
        match section {
            "" => {
                if toks.len() >= 2 && toks[1] == "atoms" {
                    natoms = Some(num(toks[0], ln)? as usize);
                } else if toks.len() >= 4 && toks[3].ends_with("hi") && toks[2].ends_with("lo") {
                    let a = match toks[2] {
                        "xlo" => 0,
                        "ylo" => 1,
                        "zlo" => 2,
                        _ => continue,
                    };
                    lo[a] = num(toks[0], ln)?;
                    hi[a] = num(toks[1], ln)?;
                }
            }
            "atoms" => {
                if toks.len() < 7 {
                    return Err(perr(
                        ln,
                        format!(
                            "atom line needs 'id type diameter density x y z', got {} fields",
                            toks.len()
                        ),
                    ));
                }
                let id = num(toks[0], ln)? as u64;
                let ty = num(toks[1], ln)?;
                let dia = num(toks[2], ln)?;
                let rho = num(toks[3], ln)?;
                if ty < 1.0 || dia <= 0.0 || rho <= 0.0 {
                    return Err(perr(
                        ln,
                        "type must be >= 1, diameter and density > 0".into(),
                    ));
                }
                let x = [num(toks[4], ln)?, num(toks[5], ln)?, num(toks[6], ln)?];
                if index.insert(id, d.ids.len()).is_some() {
                    return Err(perr(ln, format!("duplicate atom id {id}")));
                }
                d.ids.push(id);
                d.types.push(ty as u32);
                d.densities.push(rho);
                d.particles
                    .push(ParticleInit::at_rest(x, 0.5 * dia, ty as usize - 1));
            }
            "vel" => {
                if toks.len() < 4 {
                    return Err(perr(
                        ln,
                        "velocity line needs 'id vx vy vz [wx wy wz]'".into(),
                    ));
                }
                let id = num(toks[0], ln)? as u64;
                let &i = index
                    .get(&id)
                    .ok_or_else(|| perr(ln, format!("velocity for unknown atom id {id}")))?;
                d.particles[i].velocity = [num(toks[1], ln)?, num(toks[2], ln)?, num(toks[3], ln)?];
                if toks.len() >= 7 {
                    d.particles[i].omega =
                        [num(toks[4], ln)?, num(toks[5], ln)?, num(toks[6], ln)?];
                }
                nvel += 1;
            }
            _ => {}
        }
    }
    let _ = nvel;
    match natoms {
        Some(n) if n == d.ids.len() => {}
        Some(n) => {
            return Err(perr(
                0,
                format!("header says {n} atoms, Atoms section has {}", d.ids.len()),
            ))
        }
        None => return Err(perr(0, "no 'N atoms' header line".into())),
    }
    d.box_lo = lo;
    d.box_hi = hi;
    Ok(d)
}

fn io_err(path: &Path) -> impl Fn(std::io::Error) -> SimError + '_ {
    move |e| SimError::Io {
        path: path.display().to_string(),
        source: e,
    }
}

/// Write the active particles as a legacy VTK polydata file (points with radius, velocity,
/// angular velocity, id, material) for ParaView.
pub fn write_vtk(sim: &Simulation, path: &Path) -> Result<(), SimError> {
    let f = std::fs::File::create(path).map_err(io_err(path))?;
    let mut w = std::io::BufWriter::new(f);
    let p = sim.particles();
    let act: Vec<usize> = (0..p.len()).filter(|&i| p.active[i]).collect();
    let e = io_err(path);
    (|| -> std::io::Result<()> {
        writeln!(w, "# vtk DataFile Version 3.0")?;
        writeln!(
            w,
            "rigd sim step {} t {:.6e} s",
            sim.step_count(),
            sim.time_s()
        )?;
        writeln!(w, "ASCII\nDATASET POLYDATA\nPOINTS {} double", act.len())?;
        for &i in &act {
            let x = p.position[i];
            writeln!(w, "{:e} {:e} {:e}", x[0], x[1], x[2])?;
        }
        writeln!(w, "VERTICES {} {}", act.len(), 2 * act.len())?;
        for k in 0..act.len() {
            writeln!(w, "1 {k}")?;
        }
        writeln!(w, "POINT_DATA {}", act.len())?;
        writeln!(w, "SCALARS radius double 1\nLOOKUP_TABLE default")?;
        for &i in &act {
            writeln!(w, "{:e}", p.radius[i])?;
        }
        writeln!(w, "SCALARS id double 1\nLOOKUP_TABLE default")?;
        for &i in &act {
            writeln!(w, "{}", p.id[i])?;
        }
        writeln!(w, "SCALARS material int 1\nLOOKUP_TABLE default")?;
        for &i in &act {
            writeln!(w, "{}", p.material[i])?;
        }
        for (name, v) in [("velocity", &p.velocity), ("omega", &p.omega)] {
            writeln!(w, "VECTORS {name} double")?;
            for &i in &act {
                let x = v[i];
                writeln!(w, "{:e} {:e} {:e}", x[0], x[1], x[2])?;
            }
        }
        w.flush()
    })()
    .map_err(e)
}

/// A CSV table of signals (one row per sample).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SignalTable {
    /// Column names (with units).
    pub columns: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<f64>>,
}

impl SignalTable {
    /// Write as CSV.
    pub fn write_csv(&self, path: &Path) -> Result<(), SimError> {
        let mut s = self.columns.join(",");
        s.push('\n');
        for r in &self.rows {
            let line: Vec<String> = r.iter().map(|v| format!("{v:.9e}")).collect();
            s.push_str(&line.join(","));
            s.push('\n');
        }
        std::fs::write(path, s).map_err(io_err(path))
    }
}

/// Write a checkpoint file (see [`Simulation::checkpoint_bytes`]).
pub fn write_checkpoint(sim: &Simulation, path: &Path) -> Result<(), SimError> {
    std::fs::write(path, sim.checkpoint_bytes()).map_err(io_err(path))
}

/// Restore a checkpoint file onto a simulation built with the same set-up.
pub fn read_checkpoint(sim: &mut Simulation, path: &Path) -> Result<(), SimError> {
    let b = std::fs::read(path).map_err(io_err(path))?;
    sim.restore_checkpoint(&b).map_err(|e| SimError::Parse {
        path: path.display().to_string(),
        line: 0,
        message: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "LIGGGHTS data file via write_data\n\n3 atoms\n1 atom types\n\n0 0.01 xlo xhi\n0 0.01 ylo yhi\n0 0.02 zlo zhi\n\nAtoms # granular\n\n1 1 0.001695 1236 0.002 0.002 0.001 0 0 0\n2 1 0.001695 1236 0.006 0.002 0.001 0 0 0\n3 1 0.001695 1236 0.002 0.006 0.001 0 0 0\n\nVelocities\n\n2 0.1 0 0 0 0 5\n1 0 0 -0.2 0 0 0\n3 0 0 0 0 0 0\n";

    #[test]
    fn reads_liggghts_style_data() {
        let d = parse_lammps_data("s", SAMPLE).unwrap();
        assert_eq!(d.particles.len(), 3);
        assert!((d.particles[0].radius_m - 0.8475e-3).abs() < 1e-12);
        assert_eq!(d.particles[1].velocity, [0.1, 0.0, 0.0]);
        assert_eq!(d.particles[1].omega, [0.0, 0.0, 5.0]);
        assert_eq!(d.box_hi, [0.01, 0.01, 0.02]);
    }

    #[test]
    fn bad_data_names_the_line() {
        let bad = SAMPLE.replace("0.006 0.002 0.001", "0.006 nan 0.001");
        let e = parse_lammps_data("s", &bad).unwrap_err().to_string();
        assert!(e.starts_with("s:13:"), "{e}");
        let bad = SAMPLE.replace("3 atoms", "4 atoms");
        assert!(parse_lammps_data("s", &bad)
            .unwrap_err()
            .to_string()
            .contains("header says 4"));
    }
}
