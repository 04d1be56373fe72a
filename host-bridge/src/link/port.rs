//! The byte pipe under a [`super::Link`]: a serial port (`serialport`, 8N1, no flow control),
//! or anything else that implements [`Transport`] (the unit tests use an in-process device).

use std::io::{self, Read, Write};
use std::path::Path;
use std::time::Duration;

use serialport::{DataBits, FlowControl, Parity, SerialPort, SerialPortType, StopBits};

use super::LinkError;

/// A byte pipe with read timeouts.
pub trait Transport {
    /// Writes all of `bytes`, returning once the system has taken them (not once they are on
    /// the wire); `Err(TimedOut)` if it would not take them within `timeout`.
    fn write_all(&mut self, bytes: &[u8], timeout: Duration) -> io::Result<()>;
    /// Reads what has arrived, waiting up to `timeout` for the first byte: `Ok(n > 0)`,
    /// `Err(TimedOut)` when nothing came, `Ok(0)` when the other end has closed.
    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize>;
    /// Drops whatever has been received and not read yet.
    fn discard_input(&mut self) -> io::Result<()>;
    /// The port's name, for messages.
    fn name(&self) -> &str;
}

#[cfg(unix)]
type Native = serialport::TTYPort;
#[cfg(windows)]
type Native = serialport::COMPort;

/// An open serial port.
pub struct SerialTransport {
    port: Native,
    name: String,
}

impl std::fmt::Debug for SerialTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SerialTransport")
            .field("name", &self.name)
            .finish()
    }
}

/// Opens `path` at `baud`, 8N1, no flow control, for exclusive use; errors say what to do.
pub fn open(path: &str, baud: u32) -> Result<SerialTransport, LinkError> {
    let port = path.to_string();
    if !Path::new(path).exists() {
        return Err(LinkError::NoSuchPort { port });
    }
    let builder = serialport::new(path, baud)
        .data_bits(DataBits::Eight)
        .parity(Parity::None)
        .stop_bits(StopBits::One)
        .flow_control(FlowControl::None)
        .timeout(Duration::from_millis(100));
    let native = builder.open_native().map_err(|e| open_error(&port, e))?;
    Ok(SerialTransport {
        port: native,
        name: port,
    })
}

fn open_error(port: &str, e: serialport::Error) -> LinkError {
    let port = port.to_string();
    match e.kind() {
        serialport::ErrorKind::NoDevice => LinkError::PortBusy { port },
        serialport::ErrorKind::Io(io::ErrorKind::NotFound) => LinkError::NoSuchPort { port },
        serialport::ErrorKind::Io(io::ErrorKind::PermissionDenied) => {
            LinkError::PermissionDenied { port }
        }
        _ => LinkError::Unusable {
            port,
            detail: e.to_string(),
        },
    }
}

impl SerialTransport {
    fn set_timeout(&mut self, timeout: Duration) -> io::Result<()> {
        if self.port.timeout() != timeout {
            self.port
                .set_timeout(timeout)
                .map_err(|e| io::Error::other(e.to_string()))?;
        }
        Ok(())
    }
}

impl Transport for SerialTransport {
    fn write_all(&mut self, bytes: &[u8], timeout: Duration) -> io::Result<()> {
        // No flush: that is tcdrain(), which waits, without a timeout, until the bytes are on
        // the wire.
        self.set_timeout(timeout)?;
        Write::write_all(&mut self.port, bytes)
    }

    fn read_timeout(&mut self, buf: &mut [u8], timeout: Duration) -> io::Result<usize> {
        self.set_timeout(timeout)?;
        Read::read(&mut self.port, buf)
    }

    fn discard_input(&mut self) -> io::Result<()> {
        self.port
            .clear(serialport::ClearBuffer::Input)
            .map_err(|e| io::Error::other(e.to_string()))
    }

    fn name(&self) -> &str {
        &self.name
    }
}

/// One serial port present on this machine.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortInfo {
    /// Path to open (`/dev/ttyACM0`, `COM3`).
    pub name: String,
    /// What it is: `usb 0483:5740 STMicroelectronics ...`, `pci`, `bluetooth`, `unknown`.
    pub kind: String,
}

/// The serial ports present (ptys, like device-sim's, are not listed: use the path it prints).
pub fn list_ports() -> Result<Vec<PortInfo>, serialport::Error> {
    // Without libudev, serialport scans /sys/class/tty and panics if it is missing.
    #[cfg(target_os = "linux")]
    if !Path::new("/sys/class/tty").is_dir() {
        return Ok(Vec::new());
    }
    let mut ports: Vec<PortInfo> = serialport::available_ports()?
        .into_iter()
        .map(|p| PortInfo {
            name: p.port_name,
            kind: port_kind(&p.port_type),
        })
        .collect();
    ports.sort_by(|a, b| a.name.cmp(&b.name));
    Ok(ports)
}

fn port_kind(t: &SerialPortType) -> String {
    match t {
        SerialPortType::UsbPort(u) => {
            let mut s = format!("usb {:04x}:{:04x}", u.vid, u.pid);
            for part in [&u.manufacturer, &u.product, &u.serial_number]
                .into_iter()
                .flatten()
            {
                s.push(' ');
                s.push_str(part);
            }
            s
        }
        SerialPortType::PciPort => "pci".into(),
        SerialPortType::BluetoothPort => "bluetooth".into(),
        SerialPortType::Unknown => "unknown".into(),
    }
}
