//! DYNAMIXEL Protocol 2.0: the codec ([`protocol`]), the XM430-W350's control table and
//! units ([`xm430`]), sans-IO transactions ([`transaction`]), an async client
//! ([`client`]), simulated servos ([`mock`]), and bus recording and replay ([`record`]).

pub mod client;
pub mod mock;
pub mod port;
pub mod protocol;
pub mod record;
pub mod transaction;
pub mod transport;
pub mod xm430;
