//! VTK XML output: one `.vtu` unstructured grid of vertex cells per frame, and a `.pvd`
//! collection listing the frames with their times (what ParaView opens as a time series).
//!
//! Data are little-endian raw binary in an appended section (`header_type="UInt64"`): compact,
//! exact, and read by ParaView, VTK and meshio alike. Files are written to a temporary name and
//! renamed, so a frame on disk is always complete.

use silt_coupling::Particles;
use silt_math::Real;
use silt_particles::Kind;
use silt_scene::Field;
use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

/// Writes `contents` to `path` through a temporary file and a rename.
pub fn write_atomically(path: &Path, contents: &[u8]) -> std::io::Result<()> {
    let tmp = path.with_extension("part");
    {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(contents)?;
        f.sync_data().ok();
    }
    std::fs::rename(&tmp, path)
}

struct Appended {
    xml: String,
    data: Vec<u8>,
}

impl Appended {
    fn array(&mut self, kind: &str, name: Option<&str>, components: usize, bytes: &[u8]) {
        let name = name.map(|n| format!(" Name=\"{n}\"")).unwrap_or_default();
        let _ = writeln!(
            self.xml,
            "        <DataArray type=\"{kind}\"{name} NumberOfComponents=\"{components}\" format=\"appended\" offset=\"{}\"/>",
            self.data.len()
        );
        self.data.extend_from_slice(&(bytes.len() as u64).to_le_bytes());
        self.data.extend_from_slice(bytes);
    }
}

fn f64_bytes(values: impl Iterator<Item = Real>) -> Vec<u8> {
    values.flat_map(|v| v.to_le_bytes()).collect()
}

/// Writes one frame of the particles selected by `include_boundary` (fluid always), with the
/// solid fraction and the excess pore pressure as well when the store carries them.
pub fn write_vtu(
    path: &Path,
    particles: &Particles,
    fields: &[Field],
    n0: Real,
    include_boundary: bool,
) -> std::io::Result<()> {
    let selected: Vec<usize> =
        (0..particles.len()).filter(|&i| include_boundary || particles.kind[i] == Kind::Fluid).collect();
    let n = selected.len();
    let mut out = Appended { xml: String::new(), data: Vec::new() };
    let _ = writeln!(out.xml, "<?xml version=\"1.0\"?>");
    let _ = writeln!(
        out.xml,
        "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">"
    );
    let _ = writeln!(out.xml, "  <UnstructuredGrid>\n    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">");
    let _ = writeln!(out.xml, "      <PointData>");
    for field in fields {
        match field {
            Field::Velocity => {
                let b = f64_bytes(selected.iter().flat_map(|&i| {
                    let u = particles.velocity[i];
                    [u.x, u.y, 0.0]
                }));
                out.array("Float64", Some("velocity"), 3, &b);
            }
            Field::Pressure => {
                out.array("Float64", Some("pressure"), 1, &f64_bytes(selected.iter().map(|&i| particles.pressure[i])))
            }
            Field::DensityRatio => out.array(
                "Float64",
                Some("density_ratio"),
                1,
                &f64_bytes(selected.iter().map(|&i| particles.number_density[i] / n0)),
            ),
            Field::Density => {
                out.array("Float64", Some("density"), 1, &f64_bytes(selected.iter().map(|&i| particles.density[i])))
            }
            Field::Viscosity => {
                out.array("Float64", Some("viscosity"), 1, &f64_bytes(selected.iter().map(|&i| particles.viscosity[i])))
            }
            Field::Kind => {
                let b: Vec<u8> = selected.iter().map(|&i| particles.kind[i] as u8).collect();
                out.array("UInt8", Some("kind"), 1, &b);
            }
            Field::Phase => {
                let b: Vec<u8> = selected.iter().flat_map(|&i| particles.phase[i].0.to_le_bytes()).collect();
                out.array("UInt16", Some("phase"), 1, &b);
            }
            Field::Tracer => {
                let b: Vec<u8> = selected.iter().map(|&i| particles.tracer[i]).collect();
                out.array("UInt8", Some("tracer"), 1, &b);
            }
            Field::Id => {
                let b: Vec<u8> = selected.iter().flat_map(|&i| particles.id[i].0.to_le_bytes()).collect();
                out.array("UInt64", Some("id"), 1, &b);
            }
        }
    }
    // A run with the pore-pressure module always shows its state.
    if particles.carries_pore_state() {
        let b = f64_bytes(selected.iter().map(|&i| particles.solid_fraction[i]));
        out.array("Float64", Some("solid_fraction"), 1, &b);
        let b = f64_bytes(selected.iter().map(|&i| particles.pore_pressure[i]));
        out.array("Float64", Some("pore_pressure"), 1, &b);
    }
    let _ = writeln!(out.xml, "      </PointData>\n      <Points>");
    let b = f64_bytes(selected.iter().flat_map(|&i| {
        let x = particles.position[i];
        [x.x, x.y, 0.0]
    }));
    out.array("Float64", None, 3, &b);
    let _ = writeln!(out.xml, "      </Points>\n      <Cells>");
    let connectivity: Vec<u8> = (0..n as i64).flat_map(|k| k.to_le_bytes()).collect();
    out.array("Int64", Some("connectivity"), 1, &connectivity);
    let offsets: Vec<u8> = (1..=n as i64).flat_map(|k| k.to_le_bytes()).collect();
    out.array("Int64", Some("offsets"), 1, &offsets);
    // VTK cell type 1 is VTK_VERTEX.
    out.array("UInt8", Some("types"), 1, &vec![1u8; n]);
    let _ = writeln!(out.xml, "      </Cells>\n    </Piece>\n  </UnstructuredGrid>");
    let _ = write!(out.xml, "  <AppendedData encoding=\"raw\">\n   _");
    let mut bytes = out.xml.into_bytes();
    bytes.extend_from_slice(&out.data);
    bytes.extend_from_slice(b"\n  </AppendedData>\n</VTKFile>\n");
    write_atomically(path, &bytes)
}

/// Writes the `.pvd` collection of `(time [s], file name)` frames.
pub fn write_pvd(path: &Path, frames: &[(Real, String)]) -> std::io::Result<()> {
    let mut s = String::from(
        "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\">\n  <Collection>\n",
    );
    for (t, file) in frames {
        let _ = writeln!(s, "    <DataSet timestep=\"{t:.9e}\" group=\"\" part=\"0\" file=\"{file}\"/>");
    }
    s.push_str("  </Collection>\n</VTKFile>\n");
    write_atomically(path, s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use silt_math::vec2;
    use silt_particles::{BodyId, NewParticle, PhaseId};

    /// Reads back the appended block at `offset`: the UInt64 byte count, then the bytes.
    fn block(appended: &[u8], offset: usize) -> &[u8] {
        let len = u64::from_le_bytes(appended[offset..offset + 8].try_into().unwrap()) as usize;
        &appended[offset + 8..offset + 8 + len]
    }

    #[test]
    fn vtu_round_trips_positions_and_pressure() {
        let mut p = Particles::new();
        for k in 0..3 {
            p.push(NewParticle {
                kind: if k == 2 { Kind::Wall } else { Kind::Fluid },
                phase: PhaseId(0),
                body: BodyId(0),
                position: vec2(k as f64, 2.0 * k as f64),
                velocity: vec2(0.5, 0.0),
                density: 1000.0,
                viscosity: 1e-3,
                tracer: 0,
            });
        }
        p.pressure = vec![1.0, 2.0, 3.0];
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("f.vtu");
        write_vtu(&path, &p, &[Field::Pressure, Field::Kind], 1.0, false).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("NumberOfPoints=\"2\""));
        let marker = text.find("encoding=\"raw\">").unwrap();
        let start = marker + bytes[marker..].iter().position(|&b| b == b'_').unwrap();
        let appended = &bytes[start + 1..];
        // Pressure is the first array (offset 0), kind the second (offset 8 + 16).
        let pressure: Vec<f64> =
            block(appended, 0).chunks(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
        assert_eq!(pressure, vec![1.0, 2.0]);
        assert_eq!(block(appended, 24), &[0u8, 0]);
        let points_offset: usize = text
            .split("<Points>")
            .nth(1)
            .unwrap()
            .split("offset=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let pts: Vec<f64> =
            block(appended, points_offset).chunks(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
        assert_eq!(pts, vec![0.0, 0.0, 0.0, 1.0, 2.0, 0.0]);
        assert!(text.trim_end().ends_with("</VTKFile>"));
    }
}
