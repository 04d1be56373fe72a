//! `mouthpose ports`: the serial ports present, one per line with its type.

use std::io::Write;

use crate::link;

/// `mouthpose ports` arguments (none).
#[derive(Debug, Clone, clap::Args)]
pub struct PortsArgs {}

/// Lists the ports on `out`: `PATH<TAB>TYPE` per line, or `no serial ports found`.
pub fn run(_args: &PortsArgs, out: &mut dyn Write) -> anyhow::Result<()> {
    let ports = link::list_ports().map_err(|e| anyhow::anyhow!("listing serial ports: {e}"))?;
    if ports.is_empty() {
        writeln!(
            out,
            "no serial ports found (a device-sim pty is not listed: use the path it prints)"
        )?;
    }
    for p in &ports {
        writeln!(out, "{}\t{}", p.name, p.kind)?;
    }
    Ok(())
}
