//! [`LocalDiscovery`]: tells the tunnel about the run's services of this host, and only those.
//!
//! The 0.9.3 tunnel finds local services in one of two ways: its own tracker, which takes
//! *every* service of the domain, or a discovery service it subscribes to
//! (`tunnel::Config::discovery_service`). The bridge uses the second: it runs the tracker
//! itself (`iceoryx2-services-discovery`'s [`Tracker`], the one the tunnel would use) and
//! publishes `Added` for the run's six services alone, so a tool's or a test's service in the
//! run's domain never crosses to another host.

use std::collections::BTreeMap;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::{ipc, ServiceName};
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::static_config::StaticConfig;
use iceoryx2_services_discovery::service_discovery::{Discovery as DiscoveryEvent, Tracker};

use crate::services::RunService;

/// Name of the bridge's discovery service in the run's domain (never tunneled itself).
pub const DISCOVERY_SERVICE: &str = "proxima/bridge/discovery";

/// The tracker and the discovery publisher.
pub struct LocalDiscovery {
    tracker: Tracker<ipc::Service>,
    publisher: Publisher<ipc::Service, DiscoveryEvent, ()>,
    _service: PortFactory<ipc::Service, DiscoveryEvent, ()>,
    found: BTreeMap<RunService, StaticConfig>,
}

impl LocalDiscovery {
    /// Creates the discovery service (before the tunnel, which opens it) and a publisher.
    pub fn new(
        node: &proxima_protocol::Node,
        config: &iceoryx2::config::Config,
    ) -> Result<Self, String> {
        let name = ServiceName::new(DISCOVERY_SERVICE).map_err(|e| format!("{e:?}"))?;
        let service = node
            .service_builder(&name)
            .publish_subscribe::<DiscoveryEvent>()
            .max_publishers(4)
            .max_subscribers(4)
            .max_nodes(8)
            .history_size(0)
            .subscriber_max_buffer_size(16)
            .subscriber_max_borrowed_samples(2)
            .open_or_create()
            .map_err(|e| format!("cannot open the bridge's discovery service: {e:?}"))?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| format!("cannot create the bridge's discovery publisher: {e:?}"))?;
        Ok(LocalDiscovery {
            tracker: Tracker::new(config),
            publisher,
            _service: service,
            found: BTreeMap::new(),
        })
    }

    /// Looks for run services that appeared on this host since the last call and tells the
    /// tunnel about them. Returns the ones found now.
    pub fn sync(&mut self) -> Result<Vec<RunService>, String> {
        let (added, _removed) = self
            .tracker
            .sync()
            .map_err(|e| format!("cannot list the run's services: {e}"))?;
        let mut new = Vec::new();
        for id in added {
            let Some(details) = self.tracker.get(&id) else {
                continue;
            };
            let config = details.static_details.clone();
            let Some(service) = RunService::of(&config) else {
                continue;
            };
            self.publisher
                .send_copy(DiscoveryEvent::Added(config.clone()))
                .map_err(|e| format!("cannot publish a discovery event: {e:?}"))?;
            self.found.insert(service, config);
            new.push(service);
        }
        Ok(new)
    }

    /// The static config of a run service found on this host.
    pub fn config(&self, service: RunService) -> Option<&StaticConfig> {
        self.found.get(&service)
    }
}
