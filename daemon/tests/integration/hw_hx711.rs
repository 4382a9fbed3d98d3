//! The HX711 driver's real bit-level code (patterns, data-ready, decoding, gain pulses, reset)
//! against the emulated chip on its embedded-hal SPI bus, on a virtual clock (no hardware, no waits).

use rig_daemon::clock::{Clock, ClockMode};
use rig_daemon::devices::hx711::{self, Gain, Hx711Source};
use rig_daemon::devices::load_cell::{Calibration, Stability};
use rig_daemon::devices::{Balance, ErrorKind};
use rig_emulators::hx711::{ChipState, Hx711Chip};

fn cal() -> Calibration {
    Calibration {
        g_per_count: 0.002,
        tare_counts: 0.0,
    }
}

/// Run `f` on a paused runtime with an as-fast-as-possible clock.
fn virtual_time<F, Fut>(f: F)
where
    F: FnOnce(Clock) -> Fut,
    Fut: std::future::Future<Output = ()>,
{
    let rt = ClockMode::AsFastAsPossible.runtime().unwrap();
    rt.block_on(async {
        let clock = Clock::start(ClockMode::AsFastAsPossible);
        f(clock).await
    });
}

#[test]
fn reads_signed_24_bit_values_at_gain_128() {
    virtual_time(|clock| async move {
        let chip = Hx711Chip::new(ChipState::default(), move || clock.now_s());
        let state = chip.state();
        let mut src = Hx711Source::new(chip, Gain::A128, clock);
        src.reset().unwrap();
        for v in [0, 1, -1, 123_456, -654_321, 8_388_606, -8_388_607] {
            state.lock().unwrap().input_a_counts = f64::from(v);
            // The conversion already latched was made before the change: read past it.
            src.read_counts().await.unwrap();
            assert_eq!(src.read_counts().await.unwrap(), v);
        }
        let s = state.lock().unwrap();
        assert!(
            s.read_pulses.iter().all(|&p| p == 25),
            "{:?}",
            s.read_pulses
        );
        assert_eq!(s.overclocked_reads, 0);
        assert_eq!(s.power_downs, 1, "the reset");
    });
}

#[test]
fn gain_pulses_select_channel_and_gain_and_the_first_conversion_is_discarded() {
    virtual_time(|clock| async move {
        for (gain, pulses, expect) in [
            (Gain::A64, 27, 50_000),
            (Gain::B32, 26, -777),
            (Gain::A128, 25, 100_000),
        ] {
            let chip = Hx711Chip::new(
                ChipState {
                    input_a_counts: 100_000.0,
                    input_b_counts: -777.0,
                    ..ChipState::default()
                },
                move || clock.now_s(),
            );
            let state = chip.state();
            let mut src = Hx711Source::new(chip, gain, clock);
            src.reset().unwrap();
            for _ in 0..3 {
                assert_eq!(src.read_counts().await.unwrap(), expect, "{gain:?}");
            }
            let s = state.lock().unwrap();
            assert!(
                s.read_pulses.iter().all(|&p| p == pulses),
                "{:?}",
                s.read_pulses
            );
            // After the reset the chip converts at gain 128: that one is thrown away.
            let extra = u64::from(gain != Gain::A128);
            assert_eq!(s.reads, 3 + extra, "{gain:?}");
            assert_eq!(s.gain, gain);
        }
    });
}

#[test]
fn reads_wait_for_data_ready_at_the_chip_rate() {
    virtual_time(|clock| async move {
        let chip = Hx711Chip::new(
            ChipState {
                rate_sps: 10.0,
                settling_s: 0.4,
                input_a_counts: 42.0,
                ..ChipState::default()
            },
            move || clock.now_s(),
        );
        let mut src = Hx711Source::new(chip, Gain::A128, clock);
        src.reset().unwrap();
        let t0 = clock.now_s();
        src.read_counts().await.unwrap();
        let first = clock.now_s() - t0;
        assert!(
            (0.4..0.45).contains(&first),
            "first conversion after {first} s"
        );
        for _ in 0..10 {
            assert_eq!(src.read_counts().await.unwrap(), 42);
        }
        let ten = clock.now_s() - t0 - first;
        assert!((0.95..1.1).contains(&ten), "10 reads at 10/s took {ten} s");
    });
}

#[test]
fn reset_powers_down_and_the_gain_is_applied_again() {
    virtual_time(|clock| async move {
        let chip = Hx711Chip::new(
            ChipState {
                input_a_counts: 2000.0,
                ..ChipState::default()
            },
            move || clock.now_s(),
        );
        let state = chip.state();
        let mut src = Hx711Source::new(chip, Gain::A64, clock);
        src.reset().unwrap();
        assert_eq!(src.read_counts().await.unwrap(), 1000);
        src.reset().unwrap();
        assert_eq!(state.lock().unwrap().power_downs, 2);
        assert_eq!(state.lock().unwrap().gain, Gain::A128, "power-up default");
        let reads = state.lock().unwrap().reads;
        assert_eq!(src.read_counts().await.unwrap(), 1000);
        assert_eq!(state.lock().unwrap().reads, reads + 2, "one thrown away");
    });
}

#[test]
fn stuck_lines_are_typed_errors() {
    virtual_time(|clock| async move {
        let chip = Hx711Chip::new(
            ChipState {
                stuck_high: true,
                ..ChipState::default()
            },
            move || clock.now_s(),
        );
        let mut src = Hx711Source::new(chip, Gain::A128, clock);
        src.reset().unwrap();
        let e = src.read_counts().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Timeout, "{e}");
        assert!(
            e.to_string()
                .starts_with("balance backend hx711: DOUT never went low"),
            "{e}"
        );
        let chip = Hx711Chip::new(
            ChipState {
                stuck_low: true,
                ..ChipState::default()
            },
            move || clock.now_s(),
        );
        let mut src = Hx711Source::new(chip, Gain::A128, clock);
        src.reset().unwrap();
        let e = src.read_counts().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Protocol, "{e}");
        assert!(e.to_string().contains("stuck low"), "{e}");
    });
}

#[test]
fn the_hx711_balance_tares_reads_stable_and_reports_saturation() {
    virtual_time(|clock| async move {
        let chip = Hx711Chip::new(
            ChipState {
                input_a_counts: 60_000.0,
                noise_counts: 5.0,
                rate_sps: 10.0,
                ..ChipState::default()
            },
            move || clock.now_s(),
        );
        let state = chip.state();
        let mut bal =
            hx711::with_bus(chip, Gain::A128, cal(), Stability::default(), clock).unwrap();
        bal.tare().await.unwrap();
        assert!((bal.calibration().tare_counts - 60_000.0).abs() < 5.0);
        // 150 g = 75 000 counts on top.
        state.lock().unwrap().input_a_counts = 135_000.0;
        let r = bal.read().await.unwrap();
        let r2 = bal.read().await.unwrap();
        assert!(!r2.stable || !r.stable, "a step is not stable at once");
        let r = bal.read_stable().await.unwrap();
        assert!(r.stable && (r.mass_g - 150.0).abs() < 0.05, "{r:?}");
        assert!(r.raw.starts_with("hx711 "), "{}", r.raw);
        // Noise over the band: never stable, a typed error.
        state.lock().unwrap().noise_counts = 200.0;
        bal.set_stable_timeout_s(3.0);
        let e = bal.read_stable().await.unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Unstable, "{e}");
        // Past full scale the chip saturates: an overload.
        state.lock().unwrap().noise_counts = 0.0;
        state.lock().unwrap().input_a_counts = 9.0e6;
        let e = loop {
            match bal.read().await {
                Ok(_) => continue,
                Err(e) => break e,
            }
        };
        assert_eq!(e.kind(), ErrorKind::Overload, "{e}");
        assert!(e.to_string().contains("saturated"), "{e}");
    });
}
