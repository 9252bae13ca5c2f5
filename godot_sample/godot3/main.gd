extends Spatial
# stdgen's Godot 3 demo: the StdgenCharacter NativeScript (native/stdgen_godot3.c) generates the reference
# character on a Thread, so the game loop keeps running, then builds one ArrayMesh + MeshInstance per layer.
#
#   godot3 --path godot_sample/godot3                                  look at it
#   godot3-server --no-window --path godot_sample/godot3 --stdgen-test  checks, one STDGEN_GODOT3_TEST line, exit code
#   xvfb-run godot3 --path godot_sample/godot3 --stdgen-screenshot=OUT.png   renders once, saves OUT.png, exits
# --stdgen-grid=XxYxZ sets the grid (default 128x128x192: at 64x64x96 the thin cloth shell breaks up).
# --stdgen-textures=N bakes NxN textures (default 512; 0: full meshes with vertex colours, no face layers).
# --stdgen-look=YAW,PITCH turns the eyes (degrees; the iris material's uv1_offset) before the screenshot.

const REQUIRED_LAYERS = ["body", "cloth", "hair"]
# Area-weighted share of triangles whose front face (Godot 3: clockwise, as Plane(a, b, c) takes it) points
# the way stdgen's vertex normals do. The reference character's closed surfaces agree almost everywhere; a
# mesh left in glTF's counter-clockwise winding scores near 0.
const WINDING_MIN = 0.99
const SCREEN_COVERAGE_MIN = 0.03

onready var character = $StdgenCharacter
var mode = "view"
var screenshot_path = ""
var grid = [128, 128, 192]
var texture_size = 512
var look = Vector2(0, 0)
var thread = Thread.new()
var generating = false
var frames_while_generating = 0
var started_ms = 0
var generate_ms = 0


func _ready():
	for arg in OS.get_cmdline_args():
		if arg == "--stdgen-test":
			mode = "test"
		elif arg.begins_with("--stdgen-screenshot="):
			mode = "screenshot"
			screenshot_path = arg.substr(len("--stdgen-screenshot="), arg.length())
		elif arg.begins_with("--stdgen-grid="):
			var parts = arg.substr(len("--stdgen-grid="), arg.length()).split("x")
			if parts.size() != 3 or not (parts[0].is_valid_integer() and parts[1].is_valid_integer() and parts[2].is_valid_integer()):
				fail("--stdgen-grid: '%s' is not XxYxZ" % arg)
				return
			grid = [int(parts[0]), int(parts[1]), int(parts[2])]
		elif arg.begins_with("--stdgen-textures="):
			var t = arg.substr(len("--stdgen-textures="), arg.length())
			if not t.is_valid_integer():
				fail("--stdgen-textures: '%s' is not an integer" % t)
				return
			texture_size = int(t)
		elif arg.begins_with("--stdgen-look="):
			var angles = arg.substr(len("--stdgen-look="), arg.length()).split(",")
			if angles.size() != 2 or not (angles[0].is_valid_float() and angles[1].is_valid_float()):
				fail("--stdgen-look: '%s' is not YAW,PITCH" % arg)
				return
			look = Vector2(float(angles[0]), float(angles[1]))
	if not character.has_method("generate"):
		fail("the StdgenCharacter NativeScript did not load (bin/libstdgen_godot3.so: run build.sh; see the errors above)")
		return
	started_ms = OS.get_ticks_msec()
	generating = true
	var err = thread.start(self, "_generate_on_thread", grid + [texture_size])
	if err != OK:
		fail("Thread.start returned %d" % err)


func _generate_on_thread(g):
	var ok = character.generate(g[0], g[1], g[2], g[3])
	call_deferred("_on_generated", ok)


func _process(_delta):
	if generating:
		frames_while_generating += 1


func _on_generated(ok):
	thread.wait_to_finish()
	generating = false
	generate_ms = OS.get_ticks_msec() - started_ms
	if not ok:
		fail("generate(%d, %d, %d): %s" % [grid[0], grid[1], grid[2], character.get_error()])
		return
	var built = character.build_meshes()
	if built < 0:
		fail(character.get_error())
		return
	print("stdgen: %d layers generated in %d ms (%d frames drawn meanwhile), %d meshes built" % [character.layer_count(), generate_ms, frames_while_generating, built])
	frame_character()
	if look != Vector2(0, 0):
		var moved = look_at_angles(look.x, look.y)
		if moved == null:
			fail("--stdgen-look: " + character.get_error())
			return
		print("stdgen: eyes turned by yaw %.1f, pitch %.1f degrees: iris uv1_offset %s" % [look.x, look.y, str(moved)])
	if mode == "test":
		run_test()
	elif mode == "screenshot":
		take_screenshot()


# Camera in front of the character (it faces +Z), the sun from the front, above and to its left.
func frame_character():
	var box = AABB()
	var first = true
	for child in character.get_children():
		if child is MeshInstance:
			var b = child.get_transformed_aabb()
			box = b if first else box.merge(b)
			first = false
	if first:
		return
	var centre = box.position + box.size * 0.5
	var camera = $Camera
	var distance = max(box.size.y, box.size.x) * 0.5 / tan(deg2rad(camera.fov * 0.5)) * 1.15
	camera.translation = centre + Vector3(0, 0, distance + box.size.z * 0.5)
	camera.look_at(centre, Vector3.UP)
	camera.far = distance * 4.0
	$Sun.translation = centre + Vector3(1, 2, 3)
	$Sun.look_at(centre, Vector3.UP)


# The iris material of the body (surface 1, when the face layers exist), or null.
func iris_material():
	var body = character.get_node_or_null("body")
	if body == null or body.mesh == null or body.mesh.get_surface_count() < 3:
		return null
	return body.mesh.surface_get_material(1)


# Turns the eyes: the gaze contract's UV offset for (yaw, pitch), applied as the iris material's
# uv1_offset (-offset: the iris picture moves by +offset). Returns the offset, or null.
func look_at_angles(yaw, pitch):
	var offset = character.gaze_offset(yaw, pitch)
	var material = iris_material()
	if offset == null or material == null:
		return null
	material.uv1_offset = Vector3(-offset.x, -offset.y, 0)
	return offset


# The textured surfaces and the face: UVs, tangents, baked textures, the iris and brow/lash overlays and
# the gaze contract, as the C ABI gave them. Appends to `problems`; returns a summary.
func check_face_and_textures(problems):
	var face = character.face_info()
	if face == null:
		problems.append("face_info: " + character.get_error())
		return ""
	if texture_size == 0:
		if face.available:
			problems.append("face layers without textures")
		return "no-textures"
	if not face.available:
		problems.append("no face layers on the reference character: " + face.reason)
		return ""
	var iris = iris_material()
	if iris == null:
		problems.append("the body has no iris surface")
		return ""
	if not iris.params_use_alpha_scissor or iris.albedo_texture == null:
		problems.append("the iris material is not an alpha-scissored texture")
	var lash = character.get_node("body").mesh.surface_get_material(2)
	if lash == null or not lash.flags_transparent or lash.albedo_texture == null:
		problems.append("the brow/lash material is not an alpha-blended texture")
	var centre = character.gaze_offset(0, 0)
	if centre == null or centre.length() > 1e-6:
		problems.append("gaze_offset(0, 0) = %s, expected (0, 0)" % str(centre))
	var yaw = face.suggested_yaw_deg
	var pitch = face.suggested_pitch_deg
	var left = character.gaze_offset(yaw, 0)
	var right = character.gaze_offset(-yaw, 0)
	var up = character.gaze_offset(0, pitch)
	var down = character.gaze_offset(0, -pitch)
	if left == null or right == null or up == null or down == null:
		problems.append("gaze_offset at the suggested angles: " + character.get_error())
		return ""
	if not (left.x * right.x < 0.0 and abs(left.y) < 1e-6):
		problems.append("yaw +-%.1f: offsets %s and %s should move the iris in x only, opposite ways" % [yaw, str(left), str(right)])
	if not (up.y * down.y < 0.0 and abs(up.x) < 1e-6):
		problems.append("pitch +-%.1f: offsets %s and %s should move the iris in y only, opposite ways" % [pitch, str(up), str(down)])
	var moved = look_at_angles(yaw, 0)
	if moved == null or iris.uv1_offset.distance_to(Vector3(-left.x, -left.y, 0)) > 1e-6:
		problems.append("the iris material's uv1_offset %s is not -%s" % [str(iris.uv1_offset), str(left)])
	look_at_angles(0, 0)
	if character.gaze_offset("left", 0) != null or character.get_error().find("yaw_deg") < 0:
		problems.append("gaze_offset(\"left\", 0) was not refused naming yaw_deg: '%s'" % character.get_error())
	return "face(eyes=%d,yaw=%.1f:%.4f,pitch=%.1f:%.4f)" % [face.eye_count, yaw, left.x, pitch, up.y]


func run_test():
	var problems = []
	var summary = []
	var names = []
	var worst_winding = 1.0
	var n = character.layer_count()
	for i in range(n):
		var info = character.layer_info(i)
		names.append(info.name)
		if info.empty:
			if info.name in REQUIRED_LAYERS:
				problems.append("layer '%s' is empty" % info.name)
			continue
		var mi = character.get_node_or_null(info.name)
		if mi == null or not (mi is MeshInstance) or mi.mesh == null:
			problems.append("no MeshInstance with a mesh named '%s'" % info.name)
			continue
		var mesh = mi.mesh
		# The layer, plus the iris and brow/lash overlays on a baked body.
		var surfaces = 3 if info.name == "body" and texture_size > 0 else 1
		if mesh.get_surface_count() != surfaces:
			problems.append("%s: %d surfaces, expected %d" % [info.name, mesh.get_surface_count(), surfaces])
			continue
		var vc = mesh.surface_get_array_len(0)
		var ic = mesh.surface_get_array_index_len(0)
		if vc != info.vertex_count:
			problems.append("%s: the ArrayMesh has %d vertices, the C ABI view %d" % [info.name, vc, info.vertex_count])
		if ic != info.index_count:
			problems.append("%s: the ArrayMesh has %d indices, the C ABI view %d" % [info.name, ic, info.index_count])
		var arrays = mesh.surface_get_arrays(0)
		var v = arrays[Mesh.ARRAY_VERTEX]
		var nrm = arrays[Mesh.ARRAY_NORMAL]
		var col = arrays[Mesh.ARRAY_COLOR]
		var idx = arrays[Mesh.ARRAY_INDEX]
		if nrm.size() != vc or col.size() != vc:
			problems.append("%s: %d normals and %d colours for %d vertices" % [info.name, nrm.size(), col.size(), vc])
			continue
		var material = mesh.surface_get_material(0)
		if texture_size > 0:
			var uv = arrays[Mesh.ARRAY_TEX_UV]
			var tangents = arrays[Mesh.ARRAY_TANGENT]
			if uv == null or uv.size() != vc or tangents == null or tangents.size() != 4 * vc:
				problems.append("%s: UVs %s and tangents %s for %d vertices" % [info.name, str(uv.size() if uv else 0), str(tangents.size() if tangents else 0), vc])
				continue
			var albedo = material.albedo_texture if material else null
			if albedo == null or albedo.get_width() != texture_size or albedo.get_height() != texture_size or not material.normal_enabled or material.normal_texture == null:
				problems.append("%s: the material has no %dx%d base colour texture and normal map" % [info.name, texture_size, texture_size])
				continue
		elif material == null or not material.vertex_color_use_as_albedo:
			problems.append("%s: the material does not use the vertex colours" % info.name)
		var ft = info.first_triangle
		if idx.size() < 3 or ft.size() != 3 or idx[0] != ft[0] or idx[1] != ft[2] or idx[2] != ft[1]:
			problems.append("%s: first triangle %s in Godot, %s in the C ABI: expected (a, c, b) for (a, b, c)" % [info.name, str([idx[0], idx[1], idx[2]]), str(ft)])
		var agree = 0.0
		var total = 0.0
		for t in range(0, idx.size(), 3):
			var a = v[idx[t]]
			var b = v[idx[t + 1]]
			var c = v[idx[t + 2]]
			var area = (b - a).cross(c - a).length()
			if area <= 0.0:
				continue
			var face = Plane(a, b, c).normal
			var vertex_normal = nrm[idx[t]] + nrm[idx[t + 1]] + nrm[idx[t + 2]]
			total += area
			if face.dot(vertex_normal) > 0.0:
				agree += area
		var winding = agree / total if total > 0.0 else 0.0
		worst_winding = min(worst_winding, winding)
		if winding < WINDING_MIN:
			problems.append("%s: only %.4f of the triangle area faces the way its vertex normals do as Godot's clockwise front faces (need >= %.2f)" % [info.name, winding, WINDING_MIN])
		summary.append("%s(v=%d,t=%d,cw=%.4f)" % [info.name, vc, ic / 3, winding])
	for want in REQUIRED_LAYERS:
		if not (want in names):
			problems.append("no layer '%s' (the result has %s)" % [want, str(names)])
	var face_summary = check_face_and_textures(problems)
	if frames_while_generating < 1:
		problems.append("no frame was processed while generating: the game loop was blocked")
	# Bad input is refused with a message naming the value, and the result survives it.
	if character.generate(-3, 64, 96):
		problems.append("generate(-3, 64, 96) succeeded")
	elif character.get_error().find("grid_x = -3") < 0:
		problems.append("generate(-3, 64, 96) failed without naming grid_x = -3: '%s'" % character.get_error())
	# The library's own refusal comes through with its status and message (grids start at 2 cubes).
	if character.generate(1, 64, 96):
		problems.append("generate(1, 64, 96) succeeded")
	elif character.get_error().find("stdgen_generate_reference: ") < 0 or character.get_error().find("x = 1") < 0:
		problems.append("generate(1, 64, 96) failed without the library's message naming x = 1: '%s'" % character.get_error())
	else:
		print("stdgen: refused as expected: " + character.get_error())
	if character.layer_info(n) != null:
		problems.append("layer_info(%d) returned something for a %d-layer result" % [n, n])
	elif character.get_error().find("layer index %d" % n) < 0:
		problems.append("layer_info(%d) failed without naming the index: '%s'" % [n, character.get_error()])
	if character.layer_count() != n:
		problems.append("a refused call changed the result (%d layers, was %d)" % [character.layer_count(), n])
	if problems.empty():
		print("STDGEN_GODOT3_TEST: PASS grid=%dx%dx%d textures=%d layers=%s %s min_cw=%.4f (>= %.2f) frames_during_generation=%d generate_ms=%d" % [grid[0], grid[1], grid[2], texture_size, PoolStringArray(summary).join(","), face_summary, worst_winding, WINDING_MIN, frames_while_generating, generate_ms])
		finish(0)
	else:
		fail(PoolStringArray(problems).join("; "))


func take_screenshot():
	# Two frames: the meshes are uploaded, then drawn.
	yield(VisualServer, "frame_post_draw")
	yield(VisualServer, "frame_post_draw")
	var image = get_viewport().get_texture().get_data()
	image.flip_y()
	image.lock()
	var background = image.get_pixel(0, 0)
	var covered = 0
	var samples = 0
	var brightness = 0.0
	for y in range(0, image.get_height(), 2):
		for x in range(0, image.get_width(), 2):
			var p = image.get_pixel(x, y)
			samples += 1
			if abs(p.r - background.r) + abs(p.g - background.g) + abs(p.b - background.b) > 0.05:
				covered += 1
				brightness += (p.r + p.g + p.b) / 3.0
	image.unlock()
	var err = image.save_png(screenshot_path)
	if err != OK:
		fail("save_png(%s) returned %d" % [screenshot_path, err])
		return
	var coverage = float(covered) / max(samples, 1)
	var mean = brightness / max(covered, 1)
	if coverage < SCREEN_COVERAGE_MIN:
		fail("the character covers %.3f of the screenshot, need >= %.2f (%s)" % [coverage, SCREEN_COVERAGE_MIN, screenshot_path])
		return
	print("STDGEN_GODOT3_SCREENSHOT: PASS %s %dx%d coverage=%.3f mean_brightness=%.2f" % [screenshot_path, image.get_width(), image.get_height(), coverage, mean])
	finish(0)


func fail(message):
	printerr("STDGEN_GODOT3_TEST: FAIL " + message)
	if mode != "view":
		finish(1)


func finish(code):
	OS.exit_code = code
	get_tree().quit()
