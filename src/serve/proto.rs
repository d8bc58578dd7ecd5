//! The protocol's messages and service, generated at build time from proto/ (build.rs), in
//! modules named by their proto packages (the generated code refers to them by path).
#![allow(missing_docs, clippy::all, clippy::pedantic, rustdoc::all)]

pub mod dm_env_rpc {
    pub mod v1 {
        #![allow(missing_docs, clippy::all, clippy::pedantic, rustdoc::all)]
        tonic::include_proto!("dm_env_rpc.v1");

        pub mod extensions {
            pub mod properties {
                #![allow(missing_docs, clippy::all, clippy::pedantic, rustdoc::all)]
                tonic::include_proto!("dm_env_rpc.v1.extensions.properties");
            }
        }
    }
}

pub mod google {
    pub mod rpc {
        #![allow(missing_docs, clippy::all, clippy::pedantic, rustdoc::all)]
        tonic::include_proto!("google.rpc");
    }
}

pub use dm_env_rpc::v1::extensions::properties;
pub use dm_env_rpc::v1::*;
pub use google::rpc;
