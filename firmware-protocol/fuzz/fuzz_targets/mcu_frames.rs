//! Rig-MCU frame decoder: never panics, bounded, split-invariant, and every decoded message
//! re-encodes to a frame that decodes to the same message.
#![no_main]

use firmware_protocol::mcu::{encode, FrameDecoder, HostToMcu, McuToHost, FRAME_BUFFER_LEN};
use libfuzzer_sys::fuzz_target;

fn run<T>(bytes: &[u8], chunk: usize)
where
    T: serde::de::DeserializeOwned + serde::Serialize + PartialEq + core::fmt::Debug,
{
    let mut split = FrameDecoder::<T>::new();
    let mut a = Vec::new();
    for c in bytes.chunks(chunk) {
        split.push(c, |r| a.push(r));
    }
    let mut whole = FrameDecoder::<T>::new();
    let mut b = Vec::new();
    whole.push(bytes, |r| b.push(r));
    assert_eq!(a, b);
    assert_eq!(split.stats(), whole.stats());
    assert!(whole.pending_len() <= FRAME_BUFFER_LEN);
    for m in a.into_iter().flatten() {
        let frame = encode(&m).expect("decoded messages fit a frame");
        let mut again = FrameDecoder::<T>::new();
        let mut got = None;
        again.push(frame.as_bytes(), |r| got = Some(r));
        assert_eq!(got, Some(Ok(m)));
    }
}

fuzz_target!(|data: &[u8]| {
    let Some((&chunk, bytes)) = data.split_first() else {
        return;
    };
    let chunk = usize::from(chunk % 80).max(1);
    run::<HostToMcu>(bytes, chunk);
    run::<McuToHost>(bytes, chunk);
});
