// The Stdgen runtime module: UStdgenCharacterComponent and the engine-independent StdgenMeshBuilder.h.
// Not compiled in stdgen's CI (no Unreal Engine there); StdgenMeshBuilder.h is (tools/engines/run.sh).
using UnrealBuildTool;

public class Stdgen : ModuleRules
{
	public Stdgen(ReadOnlyTargetRules Target) : base(Target)
	{
		PCHUsage = PCHUsageMode.UseExplicitOrSharedPCHs;
		CppStandard = CppStandardVersion.Cpp17;

		PublicDependencyModuleNames.AddRange(new string[]
		{
			"Core",
			"CoreUObject",
			"Engine",
			"ProceduralMeshComponent",
		});

		// stdgen.h, libstdgen.so / stdgen.dll: the External module in Source/ThirdParty/stdgen.
		PublicDependencyModuleNames.Add("StdgenLibrary");
	}
}
