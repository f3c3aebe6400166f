<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-14 09:32:17.784808 by Eclipse SUMO randomTrips.py v1.28.0
<configuration>
    <net-file value="/tmp/fpcache/grid-9ab25d3f2a42/net.net.xml"/>
    <output-trip-file value="/tmp/flowplan-job0-wmm73kcf/ped.trips.xml"/>
    <persons value="True"/>
    <prefix value="ped"/>
    <trip-attributes value="type=&quot;ped&quot;"/>
    <seed value="95476"/>
    <min-distance value="80.0"/>
    <end value="120.1"/>
    <period value="2.0"/>
</configuration>
-->

<!-- generated on 2026-12-14T09:32:17.765250+00:00 by Eclipse SUMO duarouter 1.28.0
<duarouterConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/duarouterConfiguration.xsd">

    <input>
        <net-file value="/tmp/fpcache/grid-9ab25d3f2a42/net.net.xml"/>
        <route-files value="/tmp/flowplan-job0-wmm73kcf/ped.trips.xml"/>
    </input>

    <output>
        <output-file value="routes.rou.xml"/>
        <alternatives-output value="NUL"/>
    </output>

    <report>
        <no-warnings value="true"/>
        <ignore-errors value="true"/>
        <no-step-log value="true"/>
    </report>

</duarouterConfiguration>
-->

<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <person id="ped0" type="ped" depart="0.00">
        <walk edges="C1C2 D1C1 D0D1 D0right0"/>
    </person>
    <person id="ped1" type="ped" depart="2.00">
        <walk edges="A2B2 B2B1 B1B0 B0bottom1"/>
    </person>
    <person id="ped2" type="ped" depart="4.00">
        <walk edges="left3A3 A2A3 A2B2 B1B2 C1B1 D1C1"/>
    </person>
    <person id="ped3" type="ped" depart="6.00">
        <walk edges="A3A2 A2A1 A0A1 A0B0"/>
    </person>
    <person id="ped4" type="ped" depart="8.00">
        <walk edges="A2A1 A2A3 B3A3 top1B3"/>
    </person>
    <person id="ped5" type="ped" depart="10.00">
        <walk edges="A1A2 B1A1 B2B1"/>
    </person>
    <person id="ped6" type="ped" depart="12.00">
        <walk edges="D3right3 C3D3 B3C3"/>
    </person>
    <person id="ped7" type="ped" depart="14.00">
        <walk edges="C2C3 B2C2 B1B2 B1A1"/>
    </person>
    <person id="ped8" type="ped" depart="16.00">
        <walk edges="B2C2 B1B2 B1C1 C1C0 C0bottom2"/>
    </person>
    <person id="ped9" type="ped" depart="18.00">
        <walk edges="D3D2 C3D3 C3C2"/>
    </person>
    <person id="ped10" type="ped" depart="20.00">
        <walk edges="bottom1B0 B0B1 B1C1 C2C1 C2C3 C3D3 top3D3"/>
    </person>
    <person id="ped11" type="ped" depart="22.00">
        <walk edges="B0bottom1 B0C0 C0C1 C1D1"/>
    </person>
    <person id="ped12" type="ped" depart="24.00">
        <walk edges="C2D2 C2C1 C1B1"/>
    </person>
    <person id="ped13" type="ped" depart="26.00">
        <walk edges="top2C3 C3C2 C2D2 D2right2"/>
    </person>
    <person id="ped14" type="ped" depart="28.00">
        <walk edges="B0bottom1 B1B0 B2B1 B2A2 A2A3"/>
    </person>
    <person id="ped15" type="ped" depart="30.00">
        <walk edges="D2D3 C2D2 C2C1 B1C1 B1B0 B0bottom1"/>
    </person>
    <person id="ped16" type="ped" depart="32.00">
        <walk edges="A3left3 B3A3 B3B2 B1B2 C1B1 C1D1"/>
    </person>
    <person id="ped17" type="ped" depart="34.00">
        <walk edges="top0A3 B3A3 B2B3"/>
    </person>
    <person id="ped18" type="ped" depart="36.00">
        <walk edges="B2C2 C2D2 D2D1 D0D1 bottom3D0"/>
    </person>
    <person id="ped19" type="ped" depart="38.00">
        <walk edges="right1D1 D1C1 C1B1"/>
    </person>
    <person id="ped20" type="ped" depart="40.00">
        <walk edges="A3B3 B3B2 B2B1 B1B0 B0bottom1"/>
    </person>
    <person id="ped21" type="ped" depart="42.00">
        <walk edges="right0D0 D1D0 D1C1 C1B1"/>
    </person>
    <person id="ped22" type="ped" depart="44.00">
        <walk edges="B1B2 B2B3"/>
    </person>
    <person id="ped23" type="ped" depart="46.00">
        <walk edges="D3D2 D2D1 D1D0 D0C0"/>
    </person>
    <person id="ped24" type="ped" depart="48.00">
        <walk edges="top3D3 D3D2 D2D1 D1D0 D0C0"/>
    </person>
    <person id="ped25" type="ped" depart="50.00">
        <walk edges="B2B3 B1B2 C1B1 D1C1 right1D1"/>
    </person>
    <person id="ped26" type="ped" depart="52.00">
        <walk edges="D3C3 C2C3 C2C1 B1C1 B1B0 A0B0"/>
    </person>
    <person id="ped27" type="ped" depart="54.00">
        <walk edges="C2C1 C2D2 D3D2"/>
    </person>
    <person id="ped28" type="ped" depart="56.00">
        <walk edges="C2C1 D2C2"/>
    </person>
    <person id="ped29" type="ped" depart="58.00">
        <walk edges="A0A1 A2A1 left2A2"/>
    </person>
    <person id="ped30" type="ped" depart="60.00">
        <walk edges="D0right0 C0D0 B0C0"/>
    </person>
    <person id="ped31" type="ped" depart="62.00">
        <walk edges="top2C3 D3C3 D2D3"/>
    </person>
    <person id="ped32" type="ped" depart="64.00">
        <walk edges="left1A1 A2A1 A2left2"/>
    </person>
    <person id="ped33" type="ped" depart="66.00">
        <walk edges="B2A2 A2A1 A1left1"/>
    </person>
    <person id="ped34" type="ped" depart="68.00">
        <walk edges="bottom0A0 A0B0"/>
    </person>
    <person id="ped35" type="ped" depart="70.00">
        <walk edges="B2C2 B1B2 B1B0 B0A0 A0bottom0"/>
    </person>
    <person id="ped36" type="ped" depart="72.00">
        <walk edges="B0A0 B0B1 B1C1 C1D1"/>
    </person>
    <person id="ped37" type="ped" depart="74.00">
        <walk edges="C2C1 C2D2 D1D2"/>
    </person>
    <person id="ped38" type="ped" depart="76.00">
        <walk edges="C2B2 C2D2 D2D1 D1D0 D0right0"/>
    </person>
    <person id="ped39" type="ped" depart="78.00">
        <walk edges="D0D1 D0C0 C0B0 B0A0 A1A0"/>
    </person>
    <person id="ped40" type="ped" depart="80.00">
        <walk edges="bottom3D0 C0D0 B0C0 A0B0 A0bottom0"/>
    </person>
    <person id="ped41" type="ped" depart="82.00">
        <walk edges="A0left0 B0A0 C0B0 C0C1"/>
    </person>
    <person id="ped42" type="ped" depart="84.00">
        <walk edges="D1D2 D1D0 D0C0"/>
    </person>
    <person id="ped43" type="ped" depart="86.00">
        <walk edges="C3D3 D3D2 D2right2"/>
    </person>
    <person id="ped44" type="ped" depart="88.00">
        <walk edges="B3C3 B2B3 B2A2 A1A2"/>
    </person>
    <person id="ped45" type="ped" depart="90.00">
        <walk edges="B2C2 B1B2 A1B1"/>
    </person>
    <person id="ped46" type="ped" depart="92.00">
        <walk edges="D0bottom3 D1D0 D1C1 C1B1 B1B2 B3B2"/>
    </person>
    <person id="ped47" type="ped" depart="94.00">
        <walk edges="A3B3 B3B2 B1B2 C1B1"/>
    </person>
    <person id="ped48" type="ped" depart="96.00">
        <walk edges="D1D0 C1D1 B1C1 A1B1 A1A0"/>
    </person>
    <person id="ped49" type="ped" depart="98.00">
        <walk edges="top0A3 B3A3 B3B2 B1B2 C1B1 C1D1 D1D0 D0right0"/>
    </person>
    <person id="ped50" type="ped" depart="100.00">
        <walk edges="A3A2 A2A1 A0A1 B0A0"/>
    </person>
    <person id="ped51" type="ped" depart="102.00">
        <walk edges="D1D0 D1C1 C1B1 B1A1 A1A2"/>
    </person>
    <person id="ped52" type="ped" depart="104.00">
        <walk edges="C1D1 C1B1 B1B2 B3B2 B3A3 top0A3"/>
    </person>
    <person id="ped53" type="ped" depart="106.00">
        <walk edges="right0D0 D1D0 D1C1 C1B1 B1B2 A2B2"/>
    </person>
    <person id="ped54" type="ped" depart="108.00">
        <walk edges="D0D1 C0D0 B0C0 B0bottom1"/>
    </person>
    <person id="ped55" type="ped" depart="110.00">
        <walk edges="B0bottom1 B0B1 B1B2 B2C2 D2C2 D3D2"/>
    </person>
    <person id="ped56" type="ped" depart="112.00">
        <walk edges="C1D1 D0D1 D0right0"/>
    </person>
    <person id="ped57" type="ped" depart="114.00">
        <walk edges="bottom2C0 C0C1 C1D1 D1D2 D2D3 right3D3"/>
    </person>
    <person id="ped58" type="ped" depart="116.00">
        <walk edges="D0bottom3 C0D0 B0C0 B0A0 A1A0"/>
    </person>
    <person id="ped59" type="ped" depart="118.00">
        <walk edges="C2C1 B2C2 B3B2"/>
    </person>
    <person id="ped60" type="ped" depart="120.00">
        <walk edges="right0D0 D1D0 D1C1 C1B1 B1B2"/>
    </person>
</routes>
