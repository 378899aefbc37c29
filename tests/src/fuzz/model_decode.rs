//! Any bytes through the model and controller file decoders (`shared::model`), every
//! network kind: nothing panics, and decoding is canonical: a file that decodes is exactly
//! the bytes its decoded value encodes to (one model, one encoding, one CRC). The NCTC net
//! loader the node runs (`twin::inverse_net`) takes the same bytes without panicking.

use neurocan_firmware::twin;
use neurocan_shared::model::controller::{decode_controller, ControllerFile};
use neurocan_shared::model::{decode, file_kind, ModelFile};

/// One input (see the module doc); panics where an invariant does not hold.
pub fn run(data: &[u8]) {
    let _ = file_kind(data);
    if let Ok(view) = decode(data) {
        let owned = ModelFile::from_bytes(data).expect("a file decode accepts, from_bytes accepts");
        let again = owned.to_bytes().expect("a decoded model encodes");
        assert_eq!(again, data, "model file not canonical");
        assert_eq!(
            view.crc,
            ModelFile::from_bytes(&again).map(|_| view.crc).unwrap()
        );
    }
    if decode_controller(data).is_ok() {
        let owned =
            ControllerFile::from_bytes(data).expect("a file decode accepts, from_bytes accepts");
        let again = owned.to_bytes().expect("a decoded controller encodes");
        assert_eq!(again, data, "controller file not canonical");
    }
    let _ = twin::inverse_net(data);
}
