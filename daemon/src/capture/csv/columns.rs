//! Header names of the text exports, and what each column means.
//!
//! A name is taken apart into a compact base (lowercase, without spaces, `_`, `-`, `.`, `:`) and
//! a unit (in `(…)` or `[…]`, or after a last `_`), then matched against the spellings of
//! WitMotion's PC software (English and Chinese editions), its phone app, the legacy MiniIMU
//! software and common look-alikes.

use firmware_protocol::witmotion::STANDARD_GRAVITY_MS2;

/// One header name taken apart: compact lowercase base and the unit, if any.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ColumnName {
    pub compact: String,
    pub unit: Option<String>,
}

/// What a column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Role {
    /// The host's clock as each row was written (rank: lower is preferred).
    HostTime(u8),
    /// The sensor's own clock (chip time).
    ChipTime,
    /// Which sensor the row is from (name, address).
    Device,
    /// Acceleration along an axis (0, 1, 2).
    Acc(usize),
    /// Angular rate along an axis.
    Gyro(usize),
    /// Angle about an axis.
    Angle(usize),
    /// Magnetic field along an axis.
    Mag(usize),
    /// Something rigd does not use, in words.
    Other(&'static str),
}

impl Role {
    /// The role in words, for `rigd analyze --describe`.
    pub fn meaning(self, unit: Option<&str>) -> String {
        let axis = |a: usize| ["x", "y", "z"][a.min(2)];
        let unit = unit.map(|u| format!(", {u}")).unwrap_or_default();
        match self {
            Role::HostTime(_) => "host clock (when the software wrote the row)".into(),
            Role::ChipTime => "sensor clock (chip time): the sample clock".into(),
            Role::Device => "device (rows of the first one are read)".into(),
            Role::Acc(a) => format!("acceleration {}{unit}", axis(a)),
            Role::Gyro(a) => format!(
                "angular rate {}{unit} (compared to find repeated rows)",
                axis(a)
            ),
            Role::Angle(a) => format!("angle {}{unit} (not used)", axis(a)),
            Role::Mag(a) => format!("magnetic field {}{unit} (not used)", axis(a)),
            Role::Other(what) => format!("{what} (not used)"),
        }
    }
}

pub(crate) fn split_name(name: &str) -> ColumnName {
    let name = name.trim().trim_matches('"').trim();
    let mut base = name.to_owned();
    let mut unit = None;
    for (open, close) in [('(', ')'), ('[', ']'), ('（', '）')] {
        if let (Some(o), Some(c)) = (base.rfind(open), base.rfind(close)) {
            if o < c {
                let u = base[o + open.len_utf8()..c].trim().to_owned();
                base = format!("{}{}", &base[..o], &base[c + close.len_utf8()..]);
                unit = Some(u);
                break;
            }
        }
    }
    if unit.is_none() {
        // `acc_x_g`, `ax_ms2`: a unit after the last underscore.
        if let Some((head, tail)) = base.rsplit_once('_') {
            if unit_to_g(tail).is_some() && compact(head).chars().count() > 1 {
                unit = Some(tail.to_owned());
                base = head.to_owned();
            }
        }
    }
    ColumnName {
        compact: compact(&base),
        unit: unit.filter(|u| !u.is_empty()),
    }
}

fn compact(s: &str) -> String {
    s.chars()
        .filter(|c| !matches!(c, ' ' | '_' | '-' | '.' | ':' | '\t'))
        .flat_map(char::to_lowercase)
        .collect()
}

/// The axis a compact name ends in, and its stem: `accx` → (`acc`, 0).
fn axis_of(compact: &str) -> Option<(&str, usize)> {
    let last = compact.chars().last()?;
    let axis = match last {
        'x' => 0,
        'y' => 1,
        'z' => 2,
        _ => return None,
    };
    Some((&compact[..compact.len() - last.len_utf8()], axis))
}

/// Which acceleration axis a compact name is, if any.
pub(crate) fn accel_axis(compact: &str) -> Option<usize> {
    let (stem, axis) = axis_of(compact)?;
    matches!(
        stem,
        "acceleration"
            | "accelerationaxis"
            | "accel"
            | "acc"
            | "accl"
            | "a"
            | "accelerometer"
            | "加速度"
    )
    .then_some(axis)
}

fn gyro_axis(compact: &str) -> Option<usize> {
    let (stem, axis) = axis_of(compact)?;
    matches!(
        stem,
        "angularvelocity"
            | "angularrate"
            | "gyro"
            | "gyroscope"
            | "gyr"
            | "as"
            | "w"
            | "angvel"
            | "omega"
            | "角速度"
    )
    .then_some(axis)
}

fn angle_axis(compact: &str) -> Option<usize> {
    let (stem, axis) = axis_of(compact)?;
    matches!(stem, "angle" | "euler" | "角度").then_some(axis)
}

fn mag_axis(compact: &str) -> Option<usize> {
    let (stem, axis) = axis_of(compact)?;
    matches!(stem, "magneticfield" | "magnetic" | "mag" | "h" | "磁场").then_some(axis)
}

/// The factor from a unit to g; `None` if not an acceleration unit.
pub(crate) fn unit_to_g(unit: &str) -> Option<f64> {
    let u: String = unit
        .chars()
        .filter(|c| !c.is_whitespace())
        .flat_map(char::to_lowercase)
        .collect();
    match u.as_str() {
        "g" | "g0" | "gn" => Some(1.0),
        "mg" => Some(1e-3),
        "m/s²" | "m/s^2" | "m/s2" | "ms2" | "ms^-2" | "ms-2" | "m/s/s" | "m·s⁻²" | "m*s^-2"
        | "m·s^-2" | "ms⁻²" | "mps2" | "m/sec2" | "m/sec^2" => Some(1.0 / STANDARD_GRAVITY_MS2),
        _ => None,
    }
}

/// Is `unit` one a time column may carry (none, or a unit of time)?
fn time_unit(unit: Option<&str>) -> bool {
    matches!(
        unit.map(str::to_lowercase).as_deref(),
        None | Some("s") | Some("ms") | Some("us") | Some("µs") | Some("sec")
    )
}

/// The role of a column by its name.
pub(crate) fn role_of(name: &ColumnName) -> Role {
    let c = name.compact.as_str();
    if let Some(a) = accel_axis(c) {
        return Role::Acc(a);
    }
    if let Some(a) = gyro_axis(c) {
        return Role::Gyro(a);
    }
    if let Some(a) = angle_axis(c) {
        return Role::Angle(a);
    }
    if let Some(a) = mag_axis(c) {
        return Role::Mag(a);
    }
    let timed = time_unit(name.unit.as_deref());
    match c {
        "time" | "时间" | "pctime" | "systemtime" | "系统时间" if timed => Role::HostTime(0),
        "timestamp" | "datetime" if timed => Role::HostTime(2),
        "t" | "times" | "elapsedtime" if timed => Role::HostTime(3),
        "chiptime" | "片上时间" | "sensortime" | "devicetime" => Role::ChipTime,
        "devicename" | "device" | "设备名称" | "address" | "addr" | "设备地址" => {
            Role::Device
        }
        "temperature" | "temp" | "t" | "温度" => Role::Other("temperature"),
        "pressure" | "气压" => Role::Other("pressure"),
        "altitude" | "height" | "高度" | "海拔" => Role::Other("altitude"),
        "longitude" | "lon" | "经度" => Role::Other("longitude"),
        "latitude" | "lat" | "纬度" => Role::Other("latitude"),
        "q0" | "q1" | "q2" | "q3" | "四元数0" | "四元数1" | "四元数2" | "四元数3" => {
            Role::Other("quaternion")
        }
        "version" | "版本号" => Role::Other("firmware version"),
        "batterylevel" | "battery" | "电量" => Role::Other("battery"),
        _ => Role::Other("unknown"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_names_and_units() {
        for (name, axis, unit) in [
            ("Acceleration X(g)", Some(0), Some(1.0)),
            ("Acc Y(g)", Some(1), Some(1.0)),
            ("AccZ(g)", Some(2), Some(1.0)),
            ("ax(g)", Some(0), Some(1.0)),
            ("accel_y [m/s²]", Some(1), Some(1.0 / STANDARD_GRAVITY_MS2)),
            ("acc_z_g", Some(2), Some(1.0)),
            ("AX (mg)", Some(0), Some(1e-3)),
            ("加速度Y(g)", Some(1), Some(1.0)),
            ("Angle X(°)", None, None),
            ("Angular velocity X(°/s)", None, None),
            ("Magnetic field X(uT)", None, None),
            ("ShiftX(mm)", None, None),
            ("x", None, None),
        ] {
            let n = split_name(name);
            assert_eq!(accel_axis(&n.compact), axis, "{name}");
            if axis.is_some() {
                assert_eq!(n.unit.as_deref().and_then(unit_to_g), unit, "{name}");
            }
        }
        assert_eq!(split_name("Chip Time()").compact, "chiptime");
        assert_eq!(split_name("Chip Time()").unit, None);
    }

    #[test]
    fn roles_of_every_layout_s_names() {
        let role = |n: &str| role_of(&split_name(n));
        // Chinese PC software.
        assert_eq!(role("时间"), Role::HostTime(0));
        assert_eq!(role("设备名称"), Role::Device);
        assert_eq!(role("片上时间()"), Role::ChipTime);
        assert_eq!(role("角速度Z(°/s)"), Role::Gyro(2));
        assert_eq!(role("角度X(°)"), Role::Angle(0));
        assert_eq!(role("磁场Y(ʯt)"), Role::Mag(1));
        assert_eq!(role("温度(℃)"), Role::Other("temperature"));
        assert_eq!(role("四元数0()"), Role::Other("quaternion"));
        // Phone app.
        assert_eq!(role("time"), Role::HostTime(0));
        assert_eq!(role("DeviceName"), Role::Device);
        assert_eq!(role("AsX(°/s)"), Role::Gyro(0));
        assert_eq!(role("HZ(uT)"), Role::Mag(2));
        // MiniIMU: Time(s) holds a clock time; T(°) is the temperature, not a time.
        assert_eq!(role("address"), Role::Device);
        assert_eq!(role("Time(s)"), Role::HostTime(0));
        assert_eq!(role("ChipTime"), Role::ChipTime);
        assert_eq!(role("wy(deg/s)"), Role::Gyro(1));
        assert_eq!(role("T(°)"), Role::Other("temperature"));
        assert_eq!(role("t"), Role::HostTime(3));
    }
}
