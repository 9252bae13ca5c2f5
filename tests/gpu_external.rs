//! The checks `Gpu::from_external` makes on an engine's device, on device descriptions made by hand (so
//! that a device without compute, without subgroup arithmetic or below Vulkan 1.1 can be judged on a
//! machine whose only driver, lavapipe, has all of them): each refusal names the value and what is needed.

use ash::vk;
use stdgen::gpu::{check_device, DeviceFacts, REQUIRED_SUBGROUP_OPS};

fn facts() -> DeviceFacts {
    DeviceFacts {
        instance_api: vk::API_VERSION_1_2,
        device_api: vk::API_VERSION_1_3,
        families: vec![
            (vk::QueueFlags::GRAPHICS | vk::QueueFlags::TRANSFER, 1),
            (vk::QueueFlags::COMPUTE | vk::QueueFlags::TRANSFER, 2),
        ],
        subgroup_stages: vk::ShaderStageFlags::COMPUTE | vk::ShaderStageFlags::FRAGMENT,
        subgroup_ops: REQUIRED_SUBGROUP_OPS | vk::SubgroupFeatureFlags::SHUFFLE,
    }
}

fn refused(f: &DeviceFacts, family: u32, queue: u32) -> String {
    match check_device(f, family, queue) {
        Ok(()) => panic!("accepted family {family} queue {queue} of {f:?}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn external_device_requirements_are_checked_and_named() {
    let f = facts();
    assert!(check_device(&f, 1, 0).is_ok());
    assert!(check_device(&f, 1, 1).is_ok());
    let m = refused(&f, 0, 0);
    assert!(
        m.contains("queue_family_index 0 has no VK_QUEUE_COMPUTE_BIT"),
        "{m}"
    );
    assert!(m.contains("families with compute: [1]"), "{m}");
    let m = refused(&f, 2, 0);
    assert!(
        m.contains("queue_family_index 2 is out of range (the device has 2"),
        "{m}"
    );
    let m = refused(&f, 1, 2);
    assert!(
        m.contains("queue_index 2 is out of range (queue family 1 has 2"),
        "{m}"
    );
    for api in [0, vk::API_VERSION_1_0] {
        let m = refused(
            &DeviceFacts {
                instance_api: api,
                ..facts()
            },
            1,
            0,
        );
        assert!(m.contains("api_version 1.0.0 is below Vulkan 1.1"), "{m}");
    }
    let m = refused(
        &DeviceFacts {
            device_api: vk::API_VERSION_1_0,
            ..facts()
        },
        1,
        0,
    );
    assert!(m.contains("supports Vulkan 1.0.0"), "{m}");
    let m = refused(
        &DeviceFacts {
            subgroup_stages: vk::ShaderStageFlags::FRAGMENT,
            ..facts()
        },
        1,
        0,
    );
    assert!(
        m.contains("no subgroup operations in compute shaders"),
        "{m}"
    );
    let no_arith = vk::SubgroupFeatureFlags::BASIC | vk::SubgroupFeatureFlags::BALLOT;
    let m = refused(
        &DeviceFacts {
            subgroup_ops: no_arith,
            ..facts()
        },
        1,
        0,
    );
    assert!(
        m.contains("lacks subgroup operations") && m.contains("ARITHMETIC"),
        "{m}"
    );
}
