//! What a subscriber's `receive` costs with the run's iceoryx2 configuration against
//! iceoryx2's default, side by side: on an empty queue (what every poll of a waiting
//! lockstep process does) and for one sample sent and received. The only difference
//! between the two is the expired-connection buffer (`bus::EXPIRED_CONNECTIONS` against
//! iceoryx2's 128), which every `receive` walks.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rop_bus::bus::{EXPIRED_CONNECTIONS, RunId};
use rop_bus::iceoryx2::config::Config;
use rop_bus::iceoryx2::prelude::*;

fn bench_with(c: &mut Criterion, label: &str, config: &Config) {
    let node = NodeBuilder::new()
        .config(config)
        .create::<ipc::Service>()
        .expect("node");
    let service = node
        .service_builder(&ServiceName::new("rop/bench/receive").expect("name"))
        .publish_subscribe::<u64>()
        .subscriber_max_buffer_size(64)
        .open_or_create()
        .expect("service");
    let publisher = service.publisher_builder().create().expect("publisher");
    let subscriber = service.subscriber_builder().create().expect("subscriber");
    assert!(subscriber.receive().expect("connect").is_none());
    let mut g = c.benchmark_group("bus_receive");
    g.bench_function(format!("{label}/empty"), |b| {
        b.iter(|| black_box(subscriber.receive().expect("receive").is_none()))
    });
    g.bench_function(format!("{label}/send_and_receive"), |b| {
        let mut n = 0u64;
        b.iter(|| {
            n += 1;
            publisher.send_copy(n).expect("send");
            black_box(*subscriber.receive().expect("receive").expect("a sample"))
        })
    });
    g.finish();
}

fn bench(c: &mut Criterion) {
    let ours = RunId::new(&format!("benchrx-{}", std::process::id())).expect("run id");
    let ours = ours.config().expect("config");
    let mut default = ours.clone();
    default
        .defaults
        .publish_subscribe
        .subscriber_expired_connection_buffer = Config::default()
        .defaults
        .publish_subscribe
        .subscriber_expired_connection_buffer;
    bench_with(c, &format!("expired_{EXPIRED_CONNECTIONS}"), &ours);
    bench_with(c, "iceoryx2_default_expired_128", &default);
    let _ = rop_bus::health::remove_run_domain(&ours);
}

criterion_group!(benches, bench);
criterion_main!(benches);
