extends Node3D
# stdgen's Godot 4 demo: the StdgenCharacter node (a GDExtension, native/stdgen_godot4.cpp) generates the
# reference character on a stdgen job and polls it once per frame from its own _process, so the game loop
# keeps running; when the job is done it adds one MeshInstance3D per layer (body, cloth, hair) and emits
# `generated`.
#
#   godot --path godot_sample/godot4            (Godot 4.3 or newer; after build.sh)
#   godot --path godot_sample/godot4 -- --stdgen-grid=96
#
# This project is compiled in CI but never run there (no Godot 4 binary is installable on the CI machines).

@onready var character = $StdgenCharacter
var grid := 128
var frames_while_generating := 0


func _ready() -> void:
	for arg in OS.get_cmdline_user_args():
		if arg.begins_with("--stdgen-grid="):
			var value := arg.trim_prefix("--stdgen-grid=")
			if not value.is_valid_int():
				push_error("--stdgen-grid: '%s' is not an integer" % value)
				return
			grid = int(value)
	if not character.has_method("generate_reference"):
		push_error("the StdgenCharacter extension did not load (bin/libstdgen_godot4.so: run build.sh)")
		return
	character.generated.connect(_on_generated)
	character.generation_failed.connect(_on_failed)
	if not character.generate_reference(grid):
		push_error("generate_reference(%d): %s" % [grid, character.get_last_error()])


func _process(_delta: float) -> void:
	if character.is_generating():
		frames_while_generating += 1


func _on_generated(layers: int) -> void:
	print("stdgen: %d layers, %d frames drawn while generating" % [layers, frames_while_generating])
	# The gaze contract: how far the iris picture moves for a look 20 degrees to the side.
	print("stdgen: gaze_offset(20, 0) = %s %s" % [character.gaze_offset(20.0, 0.0), character.get_last_error()])
	frame_character()


func _on_failed(message: String) -> void:
	push_error("stdgen: %s" % message)


# Camera in front of the character (it faces +Z = Vector3.MODEL_FRONT).
func frame_character() -> void:
	var box := AABB()
	var first := true
	for child in character.get_children():
		if child is MeshInstance3D:
			var b: AABB = child.global_transform * child.get_aabb()
			box = b if first else box.merge(b)
			first = false
	if first:
		return
	var centre := box.position + box.size * 0.5
	var camera: Camera3D = $Camera3D
	var distance := maxf(box.size.y, box.size.x) * 0.5 / tan(deg_to_rad(camera.fov * 0.5)) * 1.15
	camera.position = centre + Vector3(0, 0, distance + box.size.z * 0.5)
	camera.look_at(centre, Vector3.UP)
	$Sun.position = centre + Vector3(1, 2, 3)
	$Sun.look_at(centre, Vector3.UP)
